"""Where the samples of an adaptive pass go: more to pixels that look noisy.

Under the relMSE the project measures, a pixel with per-sample standard
deviation s and value r given n samples adds s^2 / (n (r^2 + 0.01)); for a
fixed number of samples the sum is least with n proportional to
s / sqrt(r^2 + 0.01). :func:`pass_counts` spreads a pass that way, every
pixel keeping at least one sample so that each pass still weighs every pixel
alike (each of a pixel's m samples counts 1/m on the film: the pass is
unbiased whatever the counts, and so is the image).

The deviation is the pixel's own, shrunk towards that of its 3x3
neighbourhood's samples pooled: with the few samples a pixel has early on
its own estimate is mostly noise, and the pooled one also sees edges
(neighbours that disagree), which is where adaptive antialiasing sends its
samples."""

from __future__ import annotations

import numpy as np

from .integrators.features import LUMINANCE

#: The epsilon of the relMSE (timebound.metrics.relmse).
RELMSE_EPSILON = 0.01


#: How many samples of its own a pixel's variance counts as much as its
#: neighbourhood's: below that the pooled estimate dominates.
OWN_SAMPLES_PRIOR = 8


def noise_scores(moments: np.ndarray) -> np.ndarray:
    """Per pixel, an estimate of sqrt(variance / (mean^2 + 0.01)) of one
    sample's luminance, from PixelStats moments (H x W x 5: RGB sums, sum
    of squared luminance, count): the pixel's own variance shrunk towards
    that of its 3x3 neighbourhood's samples pooled, which counts as
    OWN_SAMPLES_PRIOR samples. Where a neighbourhood holds fewer than two
    samples the score is the largest one known (nothing is known there
    yet); with none known anywhere, all scores are one."""
    sums = np.stack([moments[..., :3] @ LUMINANCE, moments[..., 3], moments[..., 4]])
    padded = np.pad(sums, ((0, 0), (1, 1), (1, 1)))
    rows = padded[:, :-2] + padded[:, 1:-1] + padded[:, 2:]
    pooled = rows[..., :-2] + rows[..., 1:-1] + rows[..., 2:]
    h, w = moments.shape[:2]
    known = pooled[2] >= 2
    if not known.any():
        return np.ones((h, w), np.float32)
    pooled_var, pooled_mean = _variance(pooled)
    own_var, _ = _variance(sums)
    n = sums[2]
    variance = (n * own_var + OWN_SAMPLES_PRIOR * pooled_var) / (n + OWN_SAMPLES_PRIOR)
    scores = np.sqrt(variance / (pooled_mean * pooled_mean + RELMSE_EPSILON))
    return np.where(known, scores, scores[known].max())


def _variance(sums: np.ndarray):
    """Unbiased variance and mean from (sum, sum of squares, count); zero
    where fewer than two samples."""
    y, y2, n = sums
    mean = y / np.maximum(n, 1)
    variance = np.maximum(y2 / np.maximum(n, 1) - mean * mean, 0.0) * n / np.maximum(n - 1, 1)
    return np.where(n >= 2, variance, 0.0), mean


def pass_counts(scores: np.ndarray, total: int, most: int) -> np.ndarray:
    """Samples per pixel for one pass of ``total`` samples over
    ``len(scores)`` pixels: each at least one and at most ``most``, the rest
    in proportion to the scores (water-filling: clip(c x score, 1, most)
    summing to ``total``), rounded so that the sum is exact."""
    scores = np.asarray(scores, np.float64)
    k = len(scores)
    if not (k <= total <= most * k):
        raise ValueError(f"a pass of {total} samples over {k} pixels cannot give each "
                         f"between 1 and {most}")
    if k == 0:
        return np.zeros(0, np.int64)
    if scores.max() <= 0.0:
        share = np.full(k, total / k)
    else:
        share = _water_fill(scores, total, most)
        short = total - share.sum()
        if short > 0:
            # The bound holds where few pixels have a score: the rest goes to
            # the others, each by its room below the bound.
            room = most - share
            share += short * room / room.sum()
    # Systematic rounding of the shares above one: every pixel keeps its
    # first sample and the extras sum to exactly total - k.
    extras = share - 1.0
    if extras.sum() > 0:
        extras *= (total - k) / extras.sum()
    ends = np.floor(np.cumsum(extras) + 0.5).astype(np.int64)
    ends[-1] = total - k
    return 1 + np.diff(ends, prepend=0)


def _water_fill(scores: np.ndarray, total: int, most: int) -> np.ndarray:
    """clip(c x scores, 1, most) with the c that makes it sum to ``total``
    (to rounding): fixed-point steps that rescale c over the pixels strictly
    inside the bounds, which settle in a few iterations."""
    c = total / scores.sum()
    for _ in range(32):
        share = np.clip(c * scores, 1.0, most)
        if abs(share.sum() - total) <= 1e-9 * total:
            break
        free = (share > 1.0) & (share < most)
        rest = total - np.count_nonzero(share <= 1.0) - most * np.count_nonzero(share >= most)
        free_sum = scores[free].sum()
        if free_sum <= 0.0 or rest <= 0:
            c *= total / share.sum()
        else:
            c = rest / free_sum
    return np.clip(c * scores, 1.0, most)
