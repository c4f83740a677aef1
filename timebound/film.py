"""The partial image: which pixels were traced, and filling the rest.

Under a deadline some pixels may have no sample at all. Rather than leave
them black, they are filled from their traced neighbours by pull-push
(Gortler et al. 1996): the weighted image is averaged down a pyramid until
every cell has weight, then the coarse levels fill the holes of the finer
ones on the way back up. Traced pixels keep their values exactly. It runs
inside the budget, in float32, on Dr.Jit. Capped (as ``fill`` and the
filter's holes use it), it spreads each traced pixel as if no brighter than
the upper quartile of them: under relMSE a hole made too bright costs
without bound, one made too dark at most about one.
"""

from __future__ import annotations

import drjit as dr
import mitsuba as mi
import numpy as np

from .integrators.features import LUMINANCE


def coverage(weights: np.ndarray) -> np.ndarray:
    """Which pixels received sample weight (H x W bool)."""
    return weights > 0


def block_covers_film(block, width: int, height: int) -> bool:
    """Whether every pixel of the film has sample weight in this image block
    (its last channel, inside the border). A filter wider than a pixel
    covers the film long before every pixel has a sample of its own."""
    border = block.border_size()
    weight = block.tensor()[border:border + height, border:border + width, -1]
    return bool(dr.all(weight.array > 0))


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
    at 512x512 x 4 channels on two cores about 5 ms, where numpy took 10 ms
    with 5% of the pixels traced and 12-20 ms with half."""
    covered = weights > 0
    if covered.all() or not covered.any():
        return image
    h, w, c = image.shape
    source = mi.Float(np.ascontiguousarray(image, np.float32).ravel())
    weight = mi.Float(np.ascontiguousarray(weights, np.float32).ravel())
    cap = dr.opaque(mi.Float, _cap(image, covered)) if capped else None
    sizes = [(h, w)]
    while max(sizes[-1]) > 1:
        sizes.append(((sizes[-1][0] + 1) // 2, (sizes[-1][1] + 1) // 2))
    # Pull: each level holds C planes of colour times weight (the weights
    # summed and clamped to 1), then the weight, so that each push is one
    # multiply-add. Levels go up to 1x1: a level whose cells all have
    # weight passes the one below it through unchanged.
    levels = [_pull_traced(source, weight, c, cap, sizes[0], sizes[1])]
    for fine, coarse in zip(sizes[1:], sizes[2:]):
        levels.append(_pull(levels[-1], fine, coarse))
        dr.eval(levels[-1])
    top = levels[-1]
    color = [plane / dr.maximum(top[c], 1e-30) for plane in top[:c]]
    for level in range(len(levels) - 2, -1, -1):
        color = _push(color, levels[level], sizes[level + 1], sizes[level + 2])
        dr.eval(color)
    filled = _push_traced(color, source, weight, sizes[0], sizes[1])
    return filled.numpy().reshape(h, w, c).astype(image.dtype, copy=False)


def _divmod(index: mi.Int32, divisor: int):
    """``index // divisor`` and ``index % divisor`` (index >= 0) through
    float64: a vector integer division is split into scalar ones, 7x slower."""
    quotient = mi.Int32(dr.floor((mi.Float64(index) + 0.5) * dr.opaque(mi.Float64, 1 / divisor)))
    return quotient, index - quotient * dr.opaque(mi.Int32, divisor)


def _children(cell: mi.Int32, fine: tuple, coarse: tuple):
    """The flat indices in the fine level (``fine``: H, W) of the 2x2
    pixels under each ``cell`` of the coarse one, and which of them exist."""
    height, width = (dr.opaque(mi.Int32, n) for n in fine)
    cy, cx = _divmod(cell, coarse[1])
    for dy in (0, 1):
        for dx in (0, 1):
            y, x = 2 * cy + dy, 2 * cx + dx
            yield y * width + x, (y < height) & (x < width)


def _clamped(sums: list) -> list:
    """A coarse level from its sums (colour planes, then weight): the weight
    clamped to 1, the colour scaled with it."""
    clamped = dr.minimum(sums[-1], 1.0)
    scale = clamped / dr.maximum(sums[-1], 1e-30)
    return [plane * scale for plane in sums[:-1]] + [clamped]


def _pull_traced(source, weight, channels: int, cap, fine: tuple, coarse: tuple) -> list:
    """The first pull, from the film itself (``source``: H x W x C flat;
    each pixel with ``weight`` counts one), capped at ``cap`` unless None."""
    cell = dr.arange(mi.Int32, coarse[0] * coarse[1])
    sums = [mi.Float(0)] * (channels + 1)
    for pixel, exists in _children(cell, fine, coarse):
        traced = dr.select(dr.gather(mi.Float, weight, pixel, exists) > 0, 1.0, 0.0)
        values = [dr.gather(mi.Float, source, pixel * channels + k, exists) * traced
                  for k in range(channels)]
        if cap is not None:
            luminance = sum(float(LUMINANCE[k]) * values[k] for k in range(3))
            scale = dr.minimum(1.0, cap / dr.maximum(luminance, 1e-30))
            values[:3] = [value * scale for value in values[:3]]
        sums = [total + value for total, value in zip(sums, values + [traced])]
    level = _clamped(sums)
    dr.eval(level)
    return level


def _pull(level: list, fine: tuple, coarse: tuple) -> list:
    """One pull step: 2x2 sums of the fine level's planes."""
    cell = dr.arange(mi.Int32, coarse[0] * coarse[1])
    sums = [mi.Float(0)] * len(level)
    for pixel, exists in _children(cell, fine, coarse):
        sums = [total + dr.gather(mi.Float, plane, pixel, exists)
                for total, plane in zip(sums, level)]
    return _clamped(sums)


def _parent(fine: tuple, coarse: tuple):
    """Each pixel of the fine level (``fine``: H, W) and the cell above it."""
    pixel = dr.arange(mi.Int32, fine[0] * fine[1])
    y, x = _divmod(pixel, fine[1])
    return pixel, (y >> 1) * dr.opaque(mi.Int32, coarse[1]) + (x >> 1)


def _push(color: list, level: list, fine: tuple, coarse: tuple) -> list:
    """One push step: the coarse colour where the fine level lacks weight."""
    pixel, parent = _parent(fine, coarse)
    missing = 1 - dr.gather(mi.Float, level[-1], pixel)
    return [dr.fma(dr.gather(mi.Float, plane, parent), missing,
                   dr.gather(mi.Float, weighted, pixel))
            for plane, weighted in zip(color, level)]


def _push_traced(color: list, source, weight, fine: tuple, coarse: tuple) -> mi.Float:
    """The last push, onto the film (H x W x C flat): traced pixels keep
    their value exactly, the others take the colour above them. (A channel
    a kernel: Dr.Jit launches each scatter on its own.)"""
    channels = len(color)
    pixel, parent = _parent(fine, coarse)
    traced = dr.gather(mi.Float, weight, pixel) > 0
    filled = dr.empty(mi.Float, fine[0] * fine[1] * channels)
    for k, plane in enumerate(color):
        index = pixel * channels + k
        dr.scatter(filled, dr.select(traced, dr.gather(mi.Float, source, index),
                                     dr.gather(mi.Float, plane, parent)), index)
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


def _cap(image: np.ndarray, covered: np.ndarray) -> float:
    """The FILL_CAP_QUANTILE of the luminance of the traced pixels of
    ``image`` (H x W x C; ``covered``: which), from at most about
    FILL_CAP_SAMPLE of them."""
    traced = np.flatnonzero(covered)
    sample = traced[::max(1, traced.size // FILL_CAP_SAMPLE)]
    luminance = image.reshape(-1, image.shape[-1])[sample, :3] @ LUMINANCE
    k = int(FILL_CAP_QUANTILE * (luminance.size - 1))
    return max(float(np.partition(luminance, k)[k]), 0.0)
