"""What the filter and the blur gain on one scene, measured without a
reference.

``auto`` weighs the filter against the samples its time would trace by the
share of ``fill``'s error it leaves (:func:`timebound.reconstruct.filter_gain`).
Across scenes that share differs tenfold: five levels left 0.06 of it on
``env-lit.xml`` and 0.44 on ``sc98.dat`` (``timebound bench
filter-levels``), so the largest of them refuses the filter where it would
pay most. :func:`timebound.warmup` therefore measures it on the scene, from
three films of one sample a pixel traced with independent seeds.

For films x and y of the same image with independent noise of equal
variance, E d(f(x), y) = err(f(x)) + noise(y) and E d(x, y) = 2 noise, for
any reconstruction f and squared difference d, so the share of x's error
that f(x) keeps is 2 d(f(x), y) / d(x, y) - 1 (the reasoning of Lehtinen
et al.'s Noise2Noise, 2018). d is weighted as relMSE is, by one over the
image squared plus 0.01, with the third film z standing for the image (one
level of the filter on it): weights from x or y would not be independent of
their noise (a firefly in y would lower its own weight), and on
``env-lit.xml`` that made the share 0.48 where it is 0.045.

The blur (:mod:`timebound.blur`) is measured the same way, at each of its
widths, on the films as they are and on a quarter of their pixels (those
a pass cut short would trace first): there its share is of the error of
``fill`` from the same pixels, whose own error against the reference is
d(fill(x), y) less the noise of y.

A share measured at one sample a pixel does not hold at many: a
reconstruction's error is its bias, which more samples leave as it is,
plus the share of the noise it keeps, which falls as fill's error does,
so its share of fill's error grows with the samples (OIDN on the Cornell
box: 0.09 at one sample a pixel, 0.43 at 12). Two more films, of
GROWTH_SPP samples a pixel, measure each method again there (OIDN at one
sample a pixel too), and :func:`grown` draws the line between the two.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from . import identity

#: Samples a pixel of each film that measures the gain (every pixel
#: sampled, so that the films have no holes).
CALIBRATION_SPP = 1
#: Films that measure the gain: two compared, one for the weights.
CALIBRATION_FILMS = 3

#: The samples a pixel of the sparse films that measure the blur.
SPARSE_SPP = 0.25
#: Samples a pixel of the two films that measure how each share grows.
GROWTH_SPP = 4

#: The gain measured on each scene, per number of levels (1 to LEVELS).
_measured: dict = {}
#: The blur's, as a BlurGain.
_measured_blur: dict = {}
#: Each method's at GROWTH_SPP, as a Growth.
_growth: dict = {}


@dataclass(frozen=True)
class Growth:
    """The shares of fill's error measured on a scene at GROWTH_SPP samples
    a pixel: the filter's per number of levels, the blur's (at the width
    kept), and OIDN's at one sample a pixel and at GROWTH_SPP (None without
    pyoidn); and ``noise``, the relMSE of a film of one sample a pixel
    (:func:`film_noise`), from which ``auto`` predicts a render's."""

    filter: tuple
    blur: float
    oidn: tuple | None = None
    noise: float | None = None


def grown(at_one: float, at_more: float, samples_per_pixel: float) -> float:
    """A share at ``samples_per_pixel`` from the shares measured at one and
    at GROWTH_SPP: the line between the two (a bias that stays, over a
    noise that falls, is a share that grows in proportion to the samples),
    and beyond GROWTH_SPP a share that grows by the same factor for every
    GROWTH_SPP times as many samples (the filter and OIDN smooth less where
    the noise is lower, so their bias fades too: drawn on, the line would
    refuse them at long budgets where they still gain). Held at the share
    measured at GROWTH_SPP instead, it promised OIDN 0.18 of fill's error
    on ``two-spheres.xml`` at 124 samples a pixel, where it kept 0.9 (this
    way, 0.48), and 0.14 on the Cornell box at 250, where it kept 0.77
    (this way, 0.52)."""
    if samples_per_pixel <= 1.0:
        return at_one
    if samples_per_pixel >= GROWTH_SPP:
        if at_one <= 0.0:
            return at_more
        steps = math.log(samples_per_pixel / GROWTH_SPP) / math.log(GROWTH_SPP)
        return at_more * max(1.0, at_more / at_one) ** steps
    return at_one + (at_more - at_one) * (samples_per_pixel - 1.0) / (GROWTH_SPP - 1)


@dataclass(frozen=True)
class BlurGain:
    """The blur's width measured best on a scene (in sample spacings), and
    the share of ``fill``'s error it leaves there on films of SPARSE_SPP
    samples a pixel and of one."""

    spacing: float
    sparse: float
    dense: float

    def at(self, samples_per_pixel: float) -> float:
        """The share on a film of ``samples_per_pixel``: between the two
        measured, in proportion to the logarithm of the samples a pixel."""
        share = (math.log(max(samples_per_pixel, 1e-9)) - math.log(SPARSE_SPP)) / -math.log(
            SPARSE_SPP)
        share = min(1.0, max(0.0, share))
        return self.sparse + (self.dense - self.sparse) * share


def film_noise(a, b, image: np.ndarray, samples_per_pixel: float) -> float:
    """The relMSE of a film of one sample a pixel, from two renders ``a``
    and ``b`` of ``samples_per_pixel`` with independent seeds: half their
    weighted squared difference (E d(x, y) = 2 noise), times the samples a
    pixel (independent samples: the noise of the mean falls as their
    number grows)."""
    weight = 1.0 / (np.square(image) + 0.01)
    difference = np.square(a.raw[..., :3] - b.raw[..., :3])
    return 0.5 * float(np.mean(weight * difference)) * samples_per_pixel


def noise2noise_gain(filtered: np.ndarray, noisy: np.ndarray, independent: np.ndarray,
                     image: np.ndarray) -> float:
    """The share of ``noisy``'s relMSE that ``filtered`` (a reconstruction
    of it) keeps, measured against ``independent``, a film of the same noise
    and seed-independent of it; ``image`` (independent of both) stands for
    the reference in relMSE's weights. 1.0 for a film without noise."""
    weight = 1.0 / (np.square(image) + 0.01)
    between = float(np.mean(weight * np.square(noisy - independent)))
    if between <= 0.0:
        return 1.0
    return 2.0 * float(np.mean(weight * np.square(filtered - independent))) / between - 1.0


def measure(scene, **options) -> tuple:
    """Trace the CALIBRATION_FILMS films of ``scene`` (with the render
    ``options`` given, the filter's features recorded) and
    :func:`calibrate` the filter's gain on it from them."""
    from . import reconstruct
    from .api import render
    films = [render(scene, spp=CALIBRATION_SPP,
                    **{**options, "reconstruct": "filter", "seed": 1 + seed})
             for seed in range(CALIBRATION_FILMS)]
    more = [render(scene, spp=GROWTH_SPP,
                   **{**options, "reconstruct": "filter", "seed": 1 + CALIBRATION_FILMS + seed})
            for seed in range(2)]
    return calibrate(identity.scene_key(scene), films,
                     reconstruct.film_kernel(scene.sensors()[0].film().rfilter()), more)


def calibrate(scene_key, films: list, kernel: np.ndarray | None = None,
              more: list | None = None) -> tuple:
    """Measure the filter's gain on a scene from CALIBRATION_FILMS renders
    (:class:`timebound.api.Result`, ``reconstruct='filter'``, dense, seeds
    independent), at every number of levels (each film of the pair filtered,
    against the other; the mean of both), and keep it for ``scene_key``; the
    blur's too (:func:`calibrate_blur`); and from ``more``, two such renders
    of GROWTH_SPP samples a pixel, each method's :class:`Growth`."""
    from . import reconstruct

    def filtering(film, method="filter"):
        """The film reconstructed by a guided method (the filter with a
        number of levels), its guides made once."""
        weights = film.coverage.astype(np.float32)
        guides = reconstruct.Guides(film.raw[..., :3], film.stats, kernel)
        return lambda levels=reconstruct.LEVELS: reconstruct.reconstruct(
            method, film.raw, weights, guides, kernel, levels=levels)[0][..., :3]
    x, y, z = films
    filter_x, filter_y = filtering(x), filtering(y)
    image = np.maximum(filtering(z)(1), 0.0)
    calibrate_blur(scene_key, films, image)
    _measured[scene_key] = tuple(pair_share(filter_x(levels), filter_y(levels), x, y, image)
                                 for levels in range(1, reconstruct.LEVELS + 1))
    if more is not None:
        _growth[scene_key] = _calibrate_growth(filtering, more, (x, y), image,
                                               _measured_blur[scene_key].spacing)
    return _measured[scene_key]


def _calibrate_growth(filtering, more: list, films: tuple, image: np.ndarray,
                      spacing: float) -> Growth:
    """Each method's share of fill's error on the two films ``more`` of
    GROWTH_SPP samples a pixel, and OIDN's on the two ``films`` of one as
    well (:func:`pair_share`)."""
    from . import blur, reconstruct

    def denoised(film):
        return filtering(film, "oidn")()

    def blurred(film):
        return blur.blur(film.raw, film.coverage.astype(np.float32), GROWTH_SPP, spacing)[..., :3]
    a, b = more
    filter_a, filter_b = filtering(a), filtering(b)
    filter_shares = tuple(pair_share(filter_a(levels), filter_b(levels), a, b, image)
                          for levels in range(1, reconstruct.LEVELS + 1))
    oidn = None
    if reconstruct.oidn_available():
        x, y = films
        oidn = (pair_share(denoised(x), denoised(y), x, y, image),
                pair_share(denoised(a), denoised(b), a, b, image))
    return Growth(filter_shares, pair_share(blurred(a), blurred(b), a, b, image), oidn,
                  film_noise(a, b, image, GROWTH_SPP))


def pair_share(reconstructed_a: np.ndarray, reconstructed_b: np.ndarray, a, b,
               image: np.ndarray) -> float:
    """The share of fill's error that a reconstruction keeps, from two
    renders ``a`` and ``b`` of independent seeds, each reconstructed (RGB),
    against the other (:func:`noise2noise_gain`): the mean of both, at
    least 0."""
    rgb_a, rgb_b = a.raw[..., :3], b.raw[..., :3]
    return max(0.0, 0.5 * (noise2noise_gain(reconstructed_a, rgb_a, rgb_b, image)
                           + noise2noise_gain(reconstructed_b, rgb_b, rgb_a, image)))


def calibrate_blur(scene_key, films: list, image: np.ndarray) -> BlurGain:
    """Measure the blur's gain on a scene from CALIBRATION_FILMS renders (as
    :func:`calibrate` takes them; ``image``: the third filtered, which
    stands for the reference in the weights) at each of its widths, on the
    first two films and on SPARSE_SPP of their pixels, and keep, for
    ``scene_key``, the width whose larger share of the two is least. (The
    blur cannot stand for the reference: it caps the light sources, which
    then weigh as if dim, and the blur's error there as if large.)"""
    from . import blur
    from .film import pull_push
    from .policies import scrambled_zorder
    x, y, _ = films
    height, width = x.coverage.shape
    # The pixels a pass cut short at SPARSE_SPP traces (the Z-order's first).
    kept = np.zeros(height * width, np.float32)
    kept[scrambled_zorder(width, height, 0)[:int(SPARSE_SPP * height * width)]] = 1.0
    kept = kept.reshape(height, width)
    weight = 1.0 / (np.square(image) + 0.01)

    def distance(a, b):
        return float(np.mean(weight * np.square(a - b)))

    def shares(film, other):
        """The blur's shares of error at each width, from ``film`` against
        ``other``, on the sparse film and on the whole one."""
        rgb, weights, target = film.raw[..., :3], film.coverage.astype(np.float32), other.raw[..., :3]
        noise = 0.5 * distance(rgb, target)     # of one film
        sparse_weights = weights * kept
        sparse = rgb * sparse_weights[..., None]
        fill_error = distance(pull_push(sparse, sparse_weights, capped=True), target) - noise
        if noise <= 0.0 or fill_error <= 0.0:
            return [(1.0, 1.0)] * len(blur.SPACINGS)
        return [(max(0.0, distance(blur.blur(sparse, sparse_weights, SPARSE_SPP, spacing), target)
                      - noise) / fill_error,
                 max(0.0, distance(blur.blur(rgb, weights, 1.0, spacing), target) / noise - 1.0))
                for spacing in blur.SPACINGS]

    measured = [BlurGain(spacing, 0.5 * (a[0] + b[0]), 0.5 * (a[1] + b[1]))
                for spacing, a, b in zip(blur.SPACINGS, shares(x, y), shares(y, x))]
    _measured_blur[scene_key] = min(measured, key=lambda g: max(g.sparse, g.dense))
    return _measured_blur[scene_key]


def measured(scene_key) -> tuple | None:
    """The filter's gain measured on the scene, per number of levels; None
    where it was not (the scene was not warmed up for ``auto``)."""
    return _measured.get(scene_key)


def measured_blur(scene_key) -> BlurGain | None:
    """The blur's gain measured on the scene; None where it was not."""
    return _measured_blur.get(scene_key)


def measured_growth(scene_key) -> Growth | None:
    """Each method's share measured on the scene at GROWTH_SPP; None where
    it was not."""
    return _growth.get(scene_key)


def blur_spacing(scene_key) -> float:
    """The blur's width on the scene, in sample spacings: the one measured,
    else the blur's default."""
    from .blur import DEFAULT_SPACING
    measured = _measured_blur.get(scene_key)
    return measured.spacing if measured else DEFAULT_SPACING


def forget(scene_key) -> None:
    """Drop what was measured for this scene."""
    _measured.pop(scene_key, None)
    _measured_blur.pop(scene_key, None)
    _growth.pop(scene_key, None)


identity.on_release(forget)
