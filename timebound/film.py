"""The partial image: which pixels were traced, and filling the rest.

Under a deadline some pixels may have no sample at all. Rather than leave
them black, they are filled from their traced neighbours by pull-push
(Gortler et al. 1996): the weighted image is averaged down a pyramid until
every cell has weight, then the coarse levels fill the holes of the finer
ones on the way back up. Traced pixels keep their values exactly. It runs
inside the budget, in float32 with views rather than copies where it can.
"""

from __future__ import annotations

import numpy as np


def coverage(weights: np.ndarray) -> np.ndarray:
    """Which pixels received sample weight (H x W bool)."""
    return weights > 0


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
    sum_c, sum_w = _sum2x2(weighted), _sum2x2(weight)
    clamped = np.minimum(sum_w, 1.0)
    scale = clamped / np.maximum(sum_w, 1e-30)
    return sum_c * scale[..., None], clamped


def pull_push(image: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Fill the pixels of zero weight of ``image`` (H x W x C, already
    normalised) from their neighbours; pixels with weight keep their value."""
    covered = weights > 0
    if covered.all() or not covered.any():
        return image
    # Each level holds colour times weight (weights clamped to 1), so that
    # blending on the way up is one multiply-add; at the finest level the
    # blend keeps traced pixels exactly (weight 1, and their own colour).
    weight0 = covered.astype(np.float32)
    levels = [(np.asarray(image, np.float32) * weight0[..., None], weight0)]
    while min(levels[-1][1].shape) > 1 and not levels[-1][1].all():
        levels.append(_down(*levels[-1]))
    weighted, weight = levels[-1]
    color = weighted / np.maximum(weight, 1e-30)[..., None]
    for fine_weighted, fine_w in reversed(levels[:-1]):
        h, w = fine_w.shape
        hc, wc = color.shape[:2]
        up = np.broadcast_to(color[:, None, :, None], (hc, 2, wc, 2, color.shape[2]))
        up = up.reshape(2 * hc, 2 * wc, -1)[:h, :w]
        color = fine_weighted + up * (1 - fine_w)[..., None]
    return color.astype(image.dtype, copy=False)
