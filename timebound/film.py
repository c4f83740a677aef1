"""The partial image: which pixels were traced, and filling the rest.

Under a deadline some pixels may have no sample at all. Rather than leave
them black, they are filled from their traced neighbours by pull-push
(Gortler et al. 1996): the weighted image is averaged down a pyramid until
every cell has weight, then the coarse levels fill the holes of the finer
ones on the way back up. Traced pixels keep their values exactly. It runs
inside the budget, in float32. Capped (as ``fill`` and the filter's holes
use it), it spreads each traced pixel as if no brighter than the upper
quartile of them: under relMSE a hole made too bright costs without bound,
one made too dark at most about one.
"""

from __future__ import annotations

import numpy as np

from .integrators.features import LUMINANCE


def coverage(weights: np.ndarray) -> np.ndarray:
    """Which pixels received sample weight (H x W bool)."""
    return weights > 0


def block_covers_film(block, width: int, height: int) -> bool:
    """Whether every pixel of the film has sample weight in this image block
    (its last channel, inside the border). A filter wider than a pixel
    covers the film long before every pixel has a sample of its own."""
    import drjit as dr
    border = block.border_size()
    weight = block.tensor()[border:border + height, border:border + width, -1]
    return bool(dr.all(weight.array > 0))


def _sum2x2(a: np.ndarray) -> np.ndarray:
    """Sums of 2x2 blocks (odd sizes padded with zeros)."""
    h, w = a.shape[:2]
    if h & 1 or w & 1:
        padded = np.zeros((h + (h & 1), w + (w & 1)) + a.shape[2:], a.dtype)
        padded[:h, :w] = a
        a = padded
    return a[0::2, 0::2] + a[1::2, 0::2] + a[0::2, 1::2] + a[1::2, 1::2]


def _down(weighted: np.ndarray, weight: np.ndarray):
    """One pull step: 2x2 sums of weighted colour and of weight; returns the
    coarse level's weighted colour (colour times clamped weight) and weight."""
    return _clamped(_sum2x2(weighted), _sum2x2(weight))


def _clamped(sum_c: np.ndarray, sum_w: np.ndarray):
    """A coarse level from its sums: the weight clamped to 1, the colour
    scaled with it."""
    clamped = np.minimum(sum_w, 1.0)
    scale = clamped / np.maximum(sum_w, 1e-30)
    return sum_c * scale[..., None], clamped


def _up(color: np.ndarray, h: int, w: int) -> np.ndarray:
    """Each pixel of a coarse level repeated over the 2x2 pixels above it,
    cropped to h x w."""
    return np.repeat(np.repeat(color, 2, axis=0), 2, axis=1)[:h, :w]


#: Share of traced pixels up to which the finest level is summed and filled
#: pixel by pixel (bincount, fancy indexing); above it, as whole arrays.
SPARSE_SHARE = 0.2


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
    (BENCHMARKS.md, "hole-filling"). It is applied to the pixels the fill
    reads, a channel at a time: on a synthetic 512x512 film it adds about
    1 ms to the fill where a tenth is traced, 3-7 ms where half is (15 ms
    against 9-12 plain; a first version, on a copy of the image, took 19).
    Capping the pyramid's first level
    instead, cheaper still, is weaker: a cell that holds an outlier is as
    bright as the outlier's share of it."""
    covered = weights > 0
    if covered.all() or not covered.any():
        return image
    # Each level holds colour times weight (weights clamped to 1), so that
    # blending on the way up is one multiply-add; at the finest level the
    # weights are 0 or 1 and the blend keeps traced pixels exactly. Where
    # few pixels are traced, the finest level's pull and push touch those
    # alone (the first coarse level summed from them, the coarse image
    # repeated with them put back): 3 instead of 11 ms at 512x512 with 1%
    # traced; where many are, whole arrays are faster.
    h, w, c = image.shape
    dtype, image = image.dtype, np.asarray(image, np.float32)
    sparse = covered.mean() <= SPARSE_SHARE
    if sparse:
        traced = np.flatnonzero(covered)
        colours = image.reshape(-1, c)[traced]
        sources = colours
        if capped:
            luminance = colours[:, :3] @ LUMINANCE
            sources = _cap(colours.copy(), luminance, luminance)
        levels = [_first_level(traced, sources, h, w)]
    else:
        weight0 = covered.astype(np.float32)
        sources = image * weight0[..., None]
        if capped:
            luminance = image[..., :3] @ LUMINANCE
            step = max(1, covered.size // FILL_CAP_SAMPLE)     # (no full-size mask copy)
            _cap(sources, luminance, luminance.ravel()[::step][covered.ravel()[::step]])
        levels = [_down(sources, weight0)]
    while max(levels[-1][1].shape) > 1 and not levels[-1][1].all():
        levels.append(_down(*levels[-1]))
    weighted, weight = levels[-1]
    color = weighted / np.maximum(weight, 1e-30)[..., None]
    for fine_weighted, fine_w in reversed(levels[:-1]):
        up = _up(color, *fine_w.shape)
        up *= (1 - fine_w)[..., None]
        up += fine_weighted
        color = up
    filled = np.ascontiguousarray(_up(color, h, w))
    if sparse:
        filled.reshape(-1, c)[traced] = colours
    else:
        np.copyto(filled, image, where=covered[..., None])
    return filled.astype(dtype, copy=False)


def warm_up(height: int, width: int, channels: int) -> None:
    """Run each way of :func:`pull_push` once on an image of this size:
    the first calls in a process pay numpy's set-up and the page faults of
    new arrays (a first capped fill of 256x300 took 12 ms, later ones 4),
    which the first render to fill holes, inside its budget, would pay."""
    rng = np.random.default_rng(0)
    image = rng.random((height, width, channels), dtype=np.float32)
    for share in (SPARSE_SHARE / 2, 0.5):
        weights = (rng.random((height, width)) < share).astype(np.float32)
        for capped in (False, True):
            pull_push(image * weights[..., None], weights, capped=capped and channels >= 3)


def _first_level(traced: np.ndarray, colours: np.ndarray, h: int, w: int):
    """The first pull step from the traced pixels alone (flat indices and
    their colours, each of weight one): what :func:`_down` gives."""
    y, x = np.divmod(traced, w)
    h1, w1 = (h + 1) // 2, (w + 1) // 2
    cell = (y // 2) * w1 + x // 2
    count = np.bincount(cell, minlength=h1 * w1).reshape(h1, w1).astype(np.float32)
    sums = np.stack([np.bincount(cell, colours[:, k], h1 * w1)
                     for k in range(colours.shape[1])], axis=-1)
    return _clamped(sums.reshape(h1, w1, -1).astype(np.float32), count)


#: A capped pull-push spreads each traced pixel no brighter than this
#: quantile of the traced pixels' luminance.
FILL_CAP_QUANTILE = 0.75
#: Traced pixels the quantile is taken from, at most (a regular subsample).
FILL_CAP_SAMPLE = 1 << 14


def _cap(colours: np.ndarray, luminance: np.ndarray, traced: np.ndarray) -> np.ndarray:
    """Scale the RGB of ``colours`` (... x C, in place; ``luminance``: theirs)
    down to at most the FILL_CAP_QUANTILE of ``traced`` (the traced pixels'
    luminance); returns ``colours``."""
    sample = traced[::max(1, traced.size // FILL_CAP_SAMPLE)]
    if sample.size:
        k = int(FILL_CAP_QUANTILE * (sample.size - 1))
        cap = max(float(np.partition(sample, k)[k]), 0.0)
        scale = np.minimum(1.0, cap / np.maximum(luminance, 1e-30))
        for channel in range(3):        # (a channel at a time: 10x faster strided)
            colours[..., channel] *= scale
    return colours
