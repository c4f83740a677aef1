"""A blur as wide as the spacing of the samples: the cheap reconstruction
of films of a sample a pixel or fewer.

Each pixel becomes the weighted mean of the film's samples around it, by a
Gaussian whose width is ``spacing`` times the mean distance between camera
samples (one over the square root of the samples a pixel): a normalised
convolution (Knutsson and Westin 1993) of the film, each pixel weighted by
its sample weight, so that it fills holes and removes noise at once, and
narrows as the samples accumulate (at 16 samples a pixel and ``spacing``
1.5, a fourth of a pixel: next to none). It is biased, as any filter is,
and knows nothing of edges; where a film holds so few samples that the
a-trous filter's guides say little, it removes far more noise than it
adds blur: 20 ms renders, a fill's relMSE against the blur's at
``spacing`` 1.0, were 0.14 against 0.013 on ``env-lit.xml`` and 0.057
against 0.015 on ``two-spheres.xml``.

As the capped fill does, it spreads each pixel as if no brighter than a
quantile of the traced pixels (BLUR_CAP_QUANTILE; each pixel keeps its
own value in full): one bright sample spread as it is paints its
neighbourhood; on the Cornell box at 20 ms, uncapped at ``spacing`` 1.0,
relMSE 0.84, capped 0.024.

A Gaussian wider than MAX_LEVEL_SIGMA pixels runs on a level of the
pyramid (2x2 sums of colour times weight and of weight, as pull-push
pulls), as narrow there as the pyramid's own blur allows, and is read back
bilinearly: the taps a pixel reads stay under 2 x (2 RADIUS + 1), whatever
the width. Each pass is one Dr.Jit kernel of unrolled taps, RGB and weight
packed four floats a pixel (a tap is one packet gather): at 512x512, 2.2
ms for both passes on two cores, where a loop over the taps took 5-6.
"""

from __future__ import annotations

import math

import drjit as dr
import mitsuba as mi
import numpy as np

from .film import cap_luminance, cap_scale, children, pack4, pull_push, pyramid_levels

#: Widths tried at warm-up, in sample spacings (:mod:`timebound.gain`
#: keeps the one that leaves the least error on the scene), and the one
#: used where none was measured: best or within 15% of the best on five
#: scenes at 20-50 ms (1.0 on ``sc98.dat`` and ``two-spheres.xml``, 1.5-2.0
#: on ``env-lit.xml`` and the Cornell box).
SPACINGS = (1.0, 1.5, 2.0)
DEFAULT_SPACING = 1.5
#: Taps on each side of the centre, in a pass.
RADIUS = 4
#: The widest Gaussian run on the film itself, in pixels (its taps reach
#: 2.5 standard deviations); a wider one runs on a level of the pyramid.
MAX_LEVEL_SIGMA = RADIUS / 2.5
#: The widest blur, in pixels (on a film of one sample in 64 pixels).
MAX_SIGMA = 8.0
#: Each pixel spreads as if its luminance were at most this quantile of
#: the traced pixels'.
BLUR_CAP_QUANTILE = 0.95
#: Films of at most this many samples a pixel blurred on a level of the
#: pyramid pull that level from their traced pixels alone: on ``sc98.dat``
#: at 512x512, 2.5 ms against 3.6 at 0.08 samples a pixel, 3.7 against 3.9
#: at 0.25 (the pull from the whole film reads every pixel, the scatter of
#: the traced ones costs more a pixel).
FROM_SAMPLES_SPP = 0.3


def sigma_for(samples_per_pixel: float, spacing: float) -> float:
    """The blur's standard deviation in pixels, on a film of this many camera
    samples a pixel."""
    return min(MAX_SIGMA, spacing / math.sqrt(max(samples_per_pixel, 1e-6)))


def level_for(sigma: float) -> tuple[int, float]:
    """The level of the pyramid a blur of ``sigma`` pixels runs on, and its
    standard deviation there, in that level's cells: the 2x2 sums add a
    variance of a twelfth of a cell squared (a box of a cell; read back
    bilinearly, a smooth image gains next to none)."""
    level = 0
    while sigma / 2 ** level > MAX_LEVEL_SIGMA:
        level += 1
    if level == 0:
        return 0, sigma
    return level, math.sqrt(sigma ** 2 / 4 ** level - 1 / 12)


def blur(tensor: np.ndarray, weights: np.ndarray, samples_per_pixel: float,
         spacing: float) -> np.ndarray:
    """The developed film (H x W x C, C >= 3; ``weights``: its sample weight
    per pixel) blurred as the module says, on a film of ``samples_per_pixel``
    camera samples a pixel. Channels beyond RGB, and any pixel that no
    sample reaches, are filled by pull-push."""
    height, width = weights.shape
    level, sigma = level_for(sigma_for(samples_per_pixel, spacing))
    grids = pyramid_levels(height, width)
    film, grid = grids[0], grids[level]
    traced = np.flatnonzero(weights > 0)   # (on the floats: 5x as long)
    cap = dr.opaque(mi.Float, cap_luminance(tensor, traced, BLUR_CAP_QUANTILE))
    pixel = dr.arange(mi.Int32, film.pixels)
    # The pixel's own value in full: the centre tap weighs 1 in both passes
    # (on a level of the pyramid, about as much: its cell and those beside
    # it read back), so its capped share is replaced by its value: ``own``,
    # what each pixel adds beyond that share, times its weight (``at``:
    # the pixels it is of; None: all).
    if from_samples(samples_per_pixel, spacing):
        packed, own, at = _pulled_from_samples(tensor, weights, traced, cap, film, grid, level)
    else:
        packed, own, at = *_pulled(tensor, weights, cap, grids[:level + 1]), None
    falloff = dr.opaque(mi.Float, 0.5 / (sigma * sigma))
    packed = pack4(_pass(packed, grid, falloff, along_rows=True), dr.arange(mi.Int32, grid.pixels))
    dr.eval(packed)
    scale = dr.opaque(mi.Float, 0.5 ** level)
    if level == 0:      # (the last pass and what follows, one kernel)
        total = _pass(packed, grid, falloff, along_rows=False)
    else:
        packed = pack4(_pass(packed, grid, falloff, along_rows=False),
                       dr.arange(mi.Int32, grid.pixels))
        dr.eval(packed)
        total = _read_bilinearly(packed, film, grid, scale, pixel)
    reached = total.w > 0
    out = dr.empty(mi.Float, 3 * film.pixels)
    if at is None:
        total = mi.Vector4f(total.x + own.x, total.y + own.y, total.z + own.z, total.w)
    dr.scatter(out, mi.Vector3f(total.x, total.y, total.z) * dr.rcp(dr.select(reached, total.w, 1.0)),
               mi.UInt32(pixel))
    dr.eval(out, reached)
    if at is not None:
        # (at the traced pixels only, each once: elsewhere it is 0)
        own *= dr.rcp(_read_bilinearly(packed, film, grid, scale, at).w)
        dr.scatter_reduce(dr.ReduceOp.Add, out, mi.Vector3f(own.x, own.y, own.z), mi.UInt32(at),
                          mode=dr.ReduceMode.NoConflicts)
        dr.eval(out)
    image = out.numpy().reshape(height, width, 3)
    if not dr.all(reached):
        reached = np.array(reached, dtype=np.float32).reshape(height, width)
        image = pull_push(image * reached[..., None], reached)
    if tensor.shape[-1] == 3:
        return image
    result = np.array(tensor, dtype=np.float32, copy=True)
    result[..., :3] = image
    if traced.size < weights.size:
        result[..., 3:] = pull_push(np.ascontiguousarray(tensor[..., 3:]), weights)
    return result


def from_samples(samples_per_pixel: float, spacing: float) -> bool:
    """Whether the blur of a film of ``samples_per_pixel`` pulls its level
    of the pyramid from the traced pixels alone (else from the whole film,
    level by level): on a level above the film, where at most
    FROM_SAMPLES_SPP samples a pixel were traced."""
    level, _ = level_for(sigma_for(samples_per_pixel, spacing))
    return level > 0 and samples_per_pixel <= FROM_SAMPLES_SPP


def cost_kind(samples_per_pixel: float, spacing: float) -> str:
    """The cost model the blur of such a film is timed by: ``"blur"``, or
    ``"blur-sparse"`` where it pulls from the traced pixels (the two differ
    by a third at 512x512: one model of both would mispredict each)."""
    return "blur-sparse" if from_samples(samples_per_pixel, spacing) else "blur"


def _rgb(tensor: np.ndarray) -> np.ndarray:
    return np.ascontiguousarray(tensor[..., :3], np.float32).reshape(-1)


def _pulled(tensor, weights, cap, grids) -> tuple[mi.Float, mi.Color3f]:
    """The last of ``grids`` (the film first), four floats a cell: capped
    colour times weight, and weight, summed 2x2 level by level; and each
    pixel's own share beyond its capped one (see :func:`blur`)."""
    weight = mi.Float(np.ascontiguousarray(weights, np.float32).ravel())
    colour = dr.unravel(mi.Color3f, mi.Float(_rgb(tensor)))
    capped = colour * cap_scale(mi.luminance(colour), cap)
    packed = pack4(mi.Vector4f(capped.x * weight, capped.y * weight, capped.z * weight, weight),
                   dr.arange(mi.Int32, grids[0].pixels))
    for fine, coarse in zip(grids, grids[1:]):
        packed = _halved(packed, fine, coarse)
        dr.eval(packed)
    return packed, (colour - capped) * weight


def _pulled_from_samples(tensor, weights, traced: np.ndarray, cap, film, grid, level: int):
    """The level ``grid`` as :func:`_pulled` makes it (the same sums: a
    cell holds the 2^level x 2^level pixels below it), added from the
    ``traced`` pixels alone, which a sparse film holds few of; and their
    own shares (see :func:`blur`) and indices."""
    weight = mi.Float(np.ascontiguousarray(weights, np.float32).ravel()[traced])
    rgb = np.take(tensor.reshape(-1, tensor.shape[-1]), traced, axis=0)[:, :3]
    colour = dr.unravel(mi.Color3f, mi.Float(np.ascontiguousarray(rgb, np.float32).ravel()))
    capped = colour * cap_scale(mi.luminance(colour), cap)
    at = mi.Int32(traced.astype(np.int32))
    # (a cell of level L holds the pixels whose row and column, shifted
    # right by L, are its own: a multiply by 2^-L, exact in float32)
    y, x = film.position(at)
    shift = dr.opaque(mi.Float, 0.5 ** level)
    cell = mi.Int32(mi.Float(y) * shift) * grid.opaque_width + mi.Int32(mi.Float(x) * shift)
    packed = dr.zeros(mi.Float, 4 * grid.pixels)
    dr.scatter_reduce(dr.ReduceOp.Add, packed,
                      mi.Vector4f(capped.x * weight, capped.y * weight, capped.z * weight, weight),
                      mi.UInt32(cell))
    dr.eval(packed)
    return packed, (colour - capped) * weight, at


def _halved(packed: mi.Float, fine, coarse) -> mi.Float:
    """The next level of the pyramid: each cell the sum of its 2x2 pixels."""
    cell = dr.arange(mi.Int32, coarse.pixels)
    total = mi.Vector4f(0.0)
    for pixel, exists in children(cell, fine, coarse):
        total += dr.gather(mi.Vector4f, packed, pixel, exists)
    return pack4(total, cell)


def _pass(packed: mi.Float, grid, falloff: mi.Float, along_rows: bool) -> mi.Vector4f:
    """One pass of the separable Gaussian over ``grid`` (weights
    exp(-t^2 falloff), t from -RADIUS to RADIUS; outside the film, none)."""
    pixel = dr.arange(mi.Int32, grid.pixels)
    y, x = grid.position(pixel)
    total = mi.Vector4f(0.0)
    for t in range(-RADIUS, RADIUS + 1):
        qy, qx = (y, x + t) if along_rows else (y + t, x)
        inside = ((qx >= 0) & (qx < grid.opaque_width) & (qy >= 0)
                  & (qy < grid.opaque_height))
        tap = dr.gather(mi.Vector4f, packed, qy * grid.opaque_width + qx, inside)
        total += (dr.exp(-float(t * t) * falloff) if t else 1.0) * tap
    return total


def _read_bilinearly(packed: mi.Float, film, grid, scale: mi.Float,
                     pixel: mi.Int32) -> mi.Vector4f:
    """The level ``grid`` (``scale``: its cells per film pixel) at the film's
    pixels, interpolated between the centres of its cells."""
    y, x = film.position(pixel)

    def taps(position, cells):
        at = (mi.Float(position) + 0.5) * scale - 0.5
        low = mi.Int32(dr.floor(at))
        share = at - mi.Float(low)
        return ((dr.clip(low, 0, cells - 1), 1.0 - share),
                (dr.clip(low + 1, 0, cells - 1), share))
    total = mi.Vector4f(0.0)
    for row, wy in taps(y, grid.opaque_height):
        for column, wx in taps(x, grid.opaque_width):
            total += wy * wx * dr.gather(mi.Vector4f, packed, row * grid.opaque_width + column)
    return total
