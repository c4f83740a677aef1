"""The partial image: which pixels were traced, and filling the rest.

Under a deadline some pixels may have no sample at all. Rather than leave
them black, they are filled from their traced neighbours by pull-push
(Gortler et al. 1996): the weighted image is averaged down a pyramid until
every cell has weight, then the coarse levels fill the holes of the finer
ones on the way back up. Traced pixels keep their values exactly.
"""

from __future__ import annotations

import numpy as np


def coverage(weights: np.ndarray) -> np.ndarray:
    """Which pixels received sample weight (H x W bool)."""
    return weights > 0


def pull_push(image: np.ndarray, weights: np.ndarray) -> np.ndarray:
    """Fill the pixels of zero weight of ``image`` (H x W x C, already
    normalised) from their neighbours; pixels with weight keep their value."""
    covered = weights > 0
    if covered.all() or not covered.any():
        return image
    levels = [(np.where(covered[..., None], image, 0.0).astype(np.float64),
               covered.astype(np.float64))]
    while min(levels[-1][1].shape) > 1 and (levels[-1][1] == 0).any():
        color, w = levels[-1]
        h, wd = w.shape
        ph, pw = h + (h & 1), wd + (wd & 1)
        cw = np.zeros((ph, pw, color.shape[2]))
        ww = np.zeros((ph, pw))
        cw[:h, :wd] = color * w[..., None]
        ww[:h, :wd] = w
        sum_w = ww.reshape(ph // 2, 2, pw // 2, 2).sum(axis=(1, 3))
        sum_c = cw.reshape(ph // 2, 2, pw // 2, 2, -1).sum(axis=(1, 3))
        coarse = np.where(sum_w[..., None] > 0, sum_c / np.maximum(sum_w, 1e-30)[..., None], 0)
        levels.append((coarse, np.minimum(sum_w, 1.0)))
    color, w = levels[-1]
    for fine_color, fine_w in reversed(levels[:-1]):
        h, wd = fine_w.shape
        up = np.repeat(np.repeat(color, 2, axis=0), 2, axis=1)[:h, :wd]
        color = fine_w[..., None] * fine_color + (1 - fine_w[..., None]) * up
    out = np.where(covered[..., None], image, color)
    return out.astype(image.dtype)
