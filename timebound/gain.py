"""What the filter gains on one scene, measured without a reference.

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
"""

from __future__ import annotations

import numpy as np

#: Samples a pixel of each film that measures the gain (every pixel
#: sampled, so that the films have no holes).
CALIBRATION_SPP = 1
#: Films that measure the gain: two compared, one for the weights.
CALIBRATION_FILMS = 3

#: The gain measured on each scene, per number of levels (1 to LEVELS).
_measured: dict = {}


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
    return calibrate(id(scene), films,
                     reconstruct.film_kernel(scene.sensors()[0].film().rfilter()))


def calibrate(scene_key, films: list, kernel: np.ndarray | None = None) -> tuple:
    """Measure the filter's gain on a scene from CALIBRATION_FILMS renders
    (:class:`timebound.api.Result`, ``reconstruct='filter'``, dense, seeds
    independent), at every number of levels (each film of the pair filtered,
    against the other; the mean of both), and keep it for ``scene_key``."""
    from . import reconstruct

    def filtering(film):
        """The film filtered with a number of levels (its guides made once)."""
        weights = film.coverage.astype(np.float32)
        guides = reconstruct.Guides(film.raw[..., :3], film.stats, kernel)
        return lambda levels: reconstruct.reconstruct("filter", film.raw, weights, guides,
                                                      kernel, levels=levels)[0][..., :3]
    x, y, z = films
    filter_x, filter_y = filtering(x), filtering(y)
    image = np.maximum(filtering(z)(1), 0.0)
    rgb_x, rgb_y = x.raw[..., :3], y.raw[..., :3]
    gains = [0.5 * (noise2noise_gain(filter_x(levels), rgb_x, rgb_y, image)
                    + noise2noise_gain(filter_y(levels), rgb_y, rgb_x, image))
             for levels in range(1, reconstruct.LEVELS + 1)]
    _measured[scene_key] = tuple(max(0.0, g) for g in gains)
    return _measured[scene_key]


def measured(scene_key) -> tuple | None:
    """The filter's gain measured on the scene, per number of levels; None
    where it was not (the scene was not warmed up for ``auto``)."""
    return _measured.get(scene_key)


def forget(scene_key) -> None:
    _measured.pop(scene_key, None)
