"""The partial image: which pixels were traced, and filling the rest.

Under a deadline some pixels may have no sample at all. Rather than leave
them black, they are filled from their traced neighbours by pull-push
(Gortler et al. 1996): the weighted image is averaged down a pyramid until
every cell has weight, then the coarse levels fill the holes of the finer
ones on the way back up, interpolated bilinearly. Traced pixels keep
their values exactly. It runs
inside the budget, in float32, on Dr.Jit. Capped (as ``fill`` and the
filter's holes use it), it spreads each traced pixel as if no brighter than
the upper quartile of them: under relMSE a hole made too bright costs
without bound, one made too dark at most about one.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from .integrators.features import LUMINANCE


def coverage(weights: np.ndarray) -> np.ndarray:
    """Which pixels received sample weight (H x W bool)."""
    return weights > 0


def block_weight(block, width: int, height: int) -> mi.TensorXf:
    """The sample weight an image block puts into each pixel of a film of
    ``width`` x ``height`` (its last channel, inside its border)."""
    border = block.border_size()
    return block.tensor()[border:border + height, border:border + width, -1]


def block_covers_film(block, width: int, height: int) -> bool:
    """Whether every pixel of the film has sample weight in this image block.
    A filter wider than a pixel covers the film long before every pixel has
    a sample of its own."""
    return bool(dr.all(block_weight(block, width, height).array > 0))


def sample_footprint(rfilter) -> int:
    """The most pixels that one sample's weight reaches through the film's
    reconstruction filter (of radius r: pixel centres within r of it, at
    most floor(2r) + 1 of them along each axis)."""
    return (math.floor(2 * rfilter.radius()) + 1) ** 2


def pull_push(image: np.ndarray, weights: np.ndarray, capped: bool = False) -> np.ndarray:
    """Fill the pixels of zero weight of ``image`` (H x W x C, already
    normalised) from their neighbours; pixels with weight keep their value.
    ``capped`` (C >= 3): each spreads as if its luminance were at most the
    FILL_CAP_QUANTILE of the traced pixels' (RGB scaled, other channels
    kept).

    Why the cap: spread as it is, one bright sample (a highlight, the light
    itself, a first sample's outlier) paints its neighbourhood many times
    too bright: on Tachyon's ``sc98.dat`` with 12% of the pixels traced,
    plain pull-push scored 0.36, holes left black 0.29, capped 0.20
    (BENCHMARKS.md, "hole-filling"). It is applied as the first level reads
    the traced pixels: capping that level's cells instead is weaker, as a
    cell that holds an outlier is as bright as the outlier's share of it.

    The pyramid is one Dr.Jit kernel a level, whatever the share traced:
    inside renders on two cores 3.1-3.8 ms at 512x512 and about 2 ms at
    256x256 (BENCHMARKS.md, "hole-filling"), where numpy's took 10 ms at
    512x512 with 5% of the pixels traced and 23 ms with half."""
    covered = weights > 0
    if covered.all() or not covered.any():
        return image
    h, w, c = image.shape
    source = mi.Float(np.ascontiguousarray(image, np.float32).ravel())
    weight = mi.Float(np.ascontiguousarray(weights, np.float32).ravel())
    cap = dr.opaque(mi.Float, cap_luminance(image, np.flatnonzero(covered))) if capped else None
    levels = pyramid_levels(h, w)
    # Pull: each level holds C planes of colour times weight (the weights
    # summed and clamped to 1), then the weight, so that each push is one
    # multiply-add. Levels go up to 1x1: a level whose cells all have
    # weight passes the one below it through unchanged.
    pyramid = [_pull_traced(source, weight, c, cap, levels[0], levels[1])]
    for fine, coarse in zip(levels[1:], levels[2:]):
        pyramid.append(_pull(pyramid[-1], fine, coarse))
        dr.eval(pyramid[-1])
    top = pyramid[-1]
    color = [plane / dr.maximum(top[c], 1e-30) for plane in top[:c]]
    for k in range(len(pyramid) - 2, -1, -1):
        color = _push(color, pyramid[k], levels[k + 1], levels[k + 2])
        dr.eval(color)
    filled = _push_traced(color, source, weight, levels[0], levels[1])
    return filled.numpy().reshape(h, w, c).astype(image.dtype, copy=False)


@dataclass(frozen=True)
class Level:
    """A level of the pyramid (the film, then each half of the one below,
    rounded up, to 1x1): its size, and that size as the kernels read it,
    opaque (as literals, every film size would compile kernels of its own)."""
    height: int
    width: int
    opaque_height: mi.Int32
    opaque_width: mi.Int32
    #: 1 / width, for rows and columns by a float64 multiply: a vector
    #: integer division is split into scalar ones, 7x slower.
    inverse_width: mi.Float64

    @property
    def pixels(self) -> int:
        return self.height * self.width

    def position(self, index: mi.Int32):
        """Row and column of its pixels ``index``."""
        y = mi.Int32(dr.floor((mi.Float64(index) + 0.5) * self.inverse_width))
        return y, index - y * self.opaque_width


def cap_scale(luminance: mi.Float, cap: mi.Float) -> mi.Float:
    """What scales a colour of ``luminance`` to ``cap`` at most."""
    return dr.minimum(1.0, cap / dr.maximum(luminance, 1e-30))


def pack4(v: mi.Vector4f, pixel: mi.Int32) -> mi.Float:
    """A Vector4f as a flat array, four floats a pixel: a kernel then reads
    a pixel's four with one packet gather."""
    out = dr.empty(mi.Float, 4 * dr.width(pixel))
    dr.scatter(out, v, mi.UInt32(pixel))
    return out


@functools.lru_cache(maxsize=16)
def pyramid_levels(height: int, width: int) -> tuple:
    """The levels of a film's pyramid, made once per film size: each opaque
    value is a transfer of its own, which every fill would pay otherwise
    (about 60 a fill at 512x512)."""
    sizes = [(height, width)]
    while max(sizes[-1]) > 1:
        sizes.append(((sizes[-1][0] + 1) // 2, (sizes[-1][1] + 1) // 2))
    levels = tuple(Level(h, w, dr.opaque(mi.Int32, h), dr.opaque(mi.Int32, w),
                          dr.opaque(mi.Float64, 1 / w)) for h, w in sizes)
    dr.eval(levels)
    return levels


def children(cell: mi.Int32, fine: Level, coarse: Level):
    """The flat indices in ``fine`` of the 2x2 pixels under each ``cell`` of
    ``coarse``, the level above it, and which of them exist."""
    cy, cx = coarse.position(cell)
    for dy in (0, 1):
        for dx in (0, 1):
            y, x = 2 * cy + dy, 2 * cx + dx
            yield y * fine.opaque_width + x, (y < fine.opaque_height) & (x < fine.opaque_width)


def _clamped(sums: list) -> list:
    """A coarse level from its sums (colour planes, then weight): the weight
    clamped to 1, the colour scaled with it."""
    clamped = dr.minimum(sums[-1], 1.0)
    scale = clamped / dr.maximum(sums[-1], 1e-30)
    return [plane * scale for plane in sums[:-1]] + [clamped]


def _pull_traced(source, weight, channels: int, cap, fine: Level, coarse: Level) -> list:
    """The first pull, from the film itself (``source``: H x W x C flat;
    each pixel with ``weight`` counts one), capped at ``cap`` unless None."""
    cell = dr.arange(mi.Int32, coarse.pixels)
    sums = [mi.Float(0)] * (channels + 1)
    for pixel, exists in children(cell, fine, coarse):
        traced = dr.select(dr.gather(mi.Float, weight, pixel, exists) > 0, 1.0, 0.0)
        values = [dr.gather(mi.Float, source, pixel * channels + k, exists) * traced
                  for k in range(channels)]
        if cap is not None:
            scale = cap_scale(sum(float(LUMINANCE[k]) * values[k] for k in range(3)), cap)
            values[:3] = [value * scale for value in values[:3]]
        sums = [total + value for total, value in zip(sums, values + [traced])]
    level = _clamped(sums)
    dr.eval(level)
    return level


def _pull(planes: list, fine: Level, coarse: Level) -> list:
    """One pull step: 2x2 sums of the ``planes`` of ``fine``."""
    cell = dr.arange(mi.Int32, coarse.pixels)
    sums = [mi.Float(0)] * len(planes)
    for pixel, exists in children(cell, fine, coarse):
        sums = [total + dr.gather(mi.Float, plane, pixel, exists)
                for total, plane in zip(sums, planes)]
    return _clamped(sums)


def _parents(pixel: mi.Int32, fine: Level, coarse: Level) -> list:
    """The four cells of ``coarse`` around each ``pixel`` of ``fine`` and
    their bilinear weights: a coarse cell's centre lies between its 2x2
    pixels, so a pixel takes 3/4 of the cell above it and 1/4 of the next
    one towards it, in each direction (the same cell at the border). A push
    from the cell above alone paints each hole with its block's colour:
    the fill of a sparse film then scores worse by a third (``teapot.nff``
    at 20 ms, 5% of the pixels traced: relMSE 0.074 against 0.049)."""
    y, x = fine.position(pixel)
    cy, cx = y >> 1, x >> 1
    ny = dr.clip(cy + 2 * (y & 1) - 1, 0, coarse.opaque_height - 1)
    nx = dr.clip(cx + 2 * (x & 1) - 1, 0, coarse.opaque_width - 1)
    return [(row * coarse.opaque_width + column, wy * wx)
            for row, wy in ((cy, 0.75), (ny, 0.25)) for column, wx in ((cx, 0.75), (nx, 0.25))]


def _upsampled(plane: mi.Float, parents: list) -> mi.Float:
    """``plane`` of the coarse level at the fine pixels of ``parents``."""
    return sum(weight * dr.gather(mi.Float, plane, cell) for cell, weight in parents)


def _push(color: list, planes: list, fine: Level, coarse: Level) -> list:
    """One push step, onto ``fine`` (``planes``: its pulled ones): the
    colour of ``coarse``, interpolated, where it lacks weight."""
    pixel = dr.arange(mi.Int32, fine.pixels)
    parents = _parents(pixel, fine, coarse)
    missing = 1 - dr.gather(mi.Float, planes[-1], pixel)
    return [dr.fma(_upsampled(plane, parents), missing, dr.gather(mi.Float, weighted, pixel))
            for plane, weighted in zip(color, planes)]


def _push_traced(color: list, source, weight, fine: Level, coarse: Level) -> mi.Float:
    """The last push, onto the film (H x W x C flat, a lane a value):
    traced pixels keep their value exactly, the others take the colour of
    the cells above them, of their channel (read from the planes laid out
    as the film is: four gathers a lane, not four a plane)."""
    channels = len(color)
    cell = dr.arange(mi.Int32, coarse.pixels)
    above = dr.empty(mi.Float, coarse.pixels * channels)
    for k, plane in enumerate(color):
        dr.scatter(above, plane, cell * channels + k)
    index = dr.arange(mi.Int32, fine.pixels * channels)
    pixel = index // channels           # (a literal divisor: a multiply and shifts)
    channel = index - pixel * channels
    pushed = sum(weight_ * dr.gather(mi.Float, above, parent * channels + channel)
                 for parent, weight_ in _parents(pixel, fine, coarse))
    filled = dr.select(dr.gather(mi.Float, weight, pixel) > 0, source, pushed)
    dr.eval(filled)
    return filled


def warm_up(height: int, width: int, channels: int) -> None:
    """Run each way of :func:`pull_push` (capped and plain) once on an image
    of this size: the first calls in a process load its kernels and pay
    the page faults of new arrays, which the first render to fill holes,
    inside its budget, would pay."""
    rng = np.random.default_rng(0)
    image = rng.random((height, width, channels), dtype=np.float32)
    weights = (rng.random((height, width)) < 0.5).astype(np.float32)
    for capped in (False, True):
        pull_push(image * weights[..., None], weights, capped=capped and channels >= 3)


#: A capped pull-push spreads each traced pixel no brighter than this
#: quantile of the traced pixels' luminance.
FILL_CAP_QUANTILE = 0.75
#: Traced pixels the quantile is taken from, at most (a regular subsample).
FILL_CAP_SAMPLE = 1 << 14


def cap_luminance(image: np.ndarray, traced: np.ndarray,
                  quantile: float = FILL_CAP_QUANTILE) -> float:
    """The ``quantile`` of the luminance of the traced pixels of ``image``
    (H x W x C; ``traced``: their flat indices), from at most about
    FILL_CAP_SAMPLE of them."""
    sample = traced[::max(1, traced.size // FILL_CAP_SAMPLE)]
    # (np.take: a fancy index with a slice beside it took 3-5 times as long)
    luminance = np.take(image.reshape(-1, image.shape[-1]), sample, axis=0)[:, :3] @ LUMINANCE
    k = int(quantile * (luminance.size - 1))
    return max(float(np.partition(luminance, k)[k]), 0.0)
