"""The blur as wide as the spacing of the samples (timebound.blur), what it
is measured to gain on a scene, and how ``auto`` plans it."""

from __future__ import annotations

import numpy as np
import pytest

import timebound
from timebound import blur, gain, reconstruct
from timebound.film import cap_luminance, pull_push
from timebound.identity import scene_key
from timebound.planner import cost, forget

from conftest import shipped
from test_reconstruct import _models, plane_scene


def _normalised_gaussian(image, weights, sigma, radius, cap):
    """The blur's definition in numpy, in float64: the capped colour times
    the weight and the weight, each convolved with exp(-t^2 / 2 sigma^2)
    for |t| <= radius along rows and then columns (nothing outside the
    film), the pixel's own uncapped share put back, divided."""
    luminance = image @ np.array([0.212671, 0.715160, 0.072169])
    capped = image * np.minimum(1.0, cap / np.maximum(luminance, 1e-30))[..., None]
    planes = np.concatenate([capped * weights[..., None], weights[..., None]], -1).astype(float)
    taps = np.exp(-0.5 * (np.arange(-radius, radius + 1) / sigma) ** 2)
    h, w = weights.shape
    padded = np.pad(planes, ((radius, radius), (radius, radius), (0, 0)))
    rows = sum(k * padded[:, i:i + w] for i, k in enumerate(taps))
    total = sum(k * rows[i:i + h] for i, k in enumerate(taps))
    total[..., :3] += (image - capped) * weights[..., None]
    return total[..., :3] / total[..., 3:]


@pytest.mark.parametrize("shape, samples_per_pixel", [((37, 53), 1.0), ((20, 70), 4.0),
                                                      ((64, 48), 2.5)])
def test_the_blur_is_the_normalised_gaussian_of_its_definition(shape, samples_per_pixel):
    """Where it runs on the film itself, to float32's rounding, with a few
    pixels far above the cap (spread capped, their own value kept)."""
    rng = np.random.default_rng(3)
    weights = ((rng.random(shape) < 0.6) * rng.random(shape)).astype(np.float32)
    image = (rng.random(shape + (3,)) * (weights > 0)[..., None]).astype(np.float32)
    image[5, 7] = image[9, 2] = 40.0
    weights[5, 7] = weights[9, 2] = 1.0
    sigma = blur.sigma_for(samples_per_pixel, blur.DEFAULT_SPACING)
    assert blur.level_for(sigma) == (0, sigma)
    cap = cap_luminance(image, np.flatnonzero(weights > 0), blur.BLUR_CAP_QUANTILE)
    expected = _normalised_gaussian(image, weights, sigma, blur.RADIUS, cap)
    out = blur.blur(image, weights, samples_per_pixel, blur.DEFAULT_SPACING)
    assert out.shape == image.shape and out.dtype == np.float32
    assert np.allclose(out, expected, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("shape, samples_per_pixel, spacing", [((61, 83), 0.05, 1.0),
                                                               ((64, 48), 0.2, 2.0),
                                                               ((33, 130), 0.01, 1.5)])
def test_a_blur_pulled_from_the_traced_pixels_is_the_one_pulled_from_the_film(
        shape, samples_per_pixel, spacing, monkeypatch):
    """On a level of the pyramid, the cells summed from the traced pixels
    alone are those the 2x2 pulls make (odd sizes included), and each
    traced pixel's own value is put back: to float32's rounding, with
    pixels far above the cap and a channel beyond RGB."""
    rng = np.random.default_rng(11)
    weights = ((rng.random(shape) < samples_per_pixel)
               * rng.uniform(0.2, 1.0, shape)).astype(np.float32)
    image = (rng.random(shape + (4,)) * (weights > 0)[..., None]).astype(np.float32)
    traced = np.argwhere(weights > 0)
    for y, x in traced[:3]:
        image[y, x, :3] = 40.0
    assert blur.from_samples(samples_per_pixel, spacing)
    pulled = blur.blur(image, weights, samples_per_pixel, spacing)
    monkeypatch.setattr(blur, "FROM_SAMPLES_SPP", 0.0)
    assert not blur.from_samples(samples_per_pixel, spacing)
    expected = blur.blur(image, weights, samples_per_pixel, spacing)
    assert np.allclose(pulled, expected, rtol=1e-5, atol=1e-7)
    y, x = traced[0]
    assert pulled[y, x, 0] > 1.0      # (its own value kept, not the cap)


@pytest.mark.parametrize("samples_per_pixel", [0.01, 0.06, 0.3, 1.0, 4.0])
def test_the_blur_keeps_a_constant_image_at_every_width(samples_per_pixel):
    """A normalised convolution of a constant is that constant, holes
    included, on the film and on every level of the pyramid."""
    rng = np.random.default_rng(5)
    shape = (61, 83)
    weights = ((rng.random(shape) < min(1.0, samples_per_pixel))
               * rng.uniform(0.5, 1.0, shape)).astype(np.float32)
    colour = np.array([0.2, 0.5, 1.5], np.float32)
    image = np.where(weights[..., None] > 0, colour, 0.0).astype(np.float32)
    out = blur.blur(image, weights, samples_per_pixel, blur.DEFAULT_SPACING)
    assert np.allclose(out, colour, rtol=1e-5)


@pytest.mark.parametrize("samples_per_pixel", [0.3, 1 / 16, 1 / 64])
def test_a_blur_on_a_level_of_the_pyramid_is_as_wide_as_asked(samples_per_pixel):
    """An edge between two flat halves, every pixel traced, comes out as the
    integral of the blur's kernel: its standard deviation, from the
    profile's second moment, is within 5% of the one asked for, on each
    level (1 to 3) that the blur runs on."""
    sigma = blur.sigma_for(samples_per_pixel, 1.0)
    level, _ = blur.level_for(sigma)
    assert level >= 1
    height, width = 96, 160
    image = np.zeros((height, width, 3), np.float32)
    image[:, width // 2:] = 1.0
    out = blur.blur(image, np.ones((height, width), np.float32), samples_per_pixel, 1.0)
    profile = out[height // 2, :, 1].astype(float)
    density = np.diff(profile)                        # the kernel, across the edge
    offsets = np.arange(len(density)) + 0.5 - (width // 2 - 0.5)
    measured = np.sqrt(np.sum(density * offsets ** 2) / np.sum(density))
    assert measured == pytest.approx(sigma, rel=0.05)


def test_the_blur_removes_most_of_the_noise_of_a_sparse_film():
    """A smooth image with Gaussian noise of variance s^2 at a quarter of
    its pixels: the fill keeps each traced pixel's noise (a quarter of the
    pixels at s^2: an MSE of s^2 / 4 at least), where the blur, 3 pixels
    wide, averages about 4 pi sigma^2 / 4 = 28 samples (s^2 / 28, and a
    bias of sigma^2 / 2 times the image's curvature, here 1% of s^2). Bound:
    half the fill's least MSE."""
    rng = np.random.default_rng(11)
    height, width = 128, 160
    y, x = np.mgrid[0:height, 0:width].astype(np.float32)
    clean = np.repeat((1.0 + 0.3 * np.sin(x / 40.0) * np.cos(y / 50.0))[..., None], 3, axis=2)
    s = 0.3
    weights = (rng.random((height, width)) < 0.25).astype(np.float32)
    noisy = (clean + s * rng.standard_normal(clean.shape)) * weights[..., None]
    blurred = blur.blur(noisy.astype(np.float32), weights, 0.25, 1.5)
    filled = pull_push(noisy.astype(np.float32), weights, capped=True)
    fill_least = s ** 2 / 4
    assert np.mean(np.square(filled - clean)) > fill_least
    assert np.mean(np.square(blurred - clean)) < 0.5 * fill_least


def test_the_blurs_gain_is_measured_at_each_density():
    """On the Cornell box at one sample a pixel the blur removes most of
    the noise; on a quarter of its pixels, most of the error of the fill of
    them. The width kept is one of those tried."""
    scene = shipped("cornell-box.xml", res=48, spp=4)
    films = [timebound.render(scene, spp=1, seed=seed, reconstruct="filter")
             for seed in (1, 2, 3)]
    kernel = reconstruct.film_kernel(scene.sensors()[0].film().rfilter())
    try:
        gain.calibrate("three films", films, kernel)
        measured = gain.measured_blur("three films")
        assert measured.spacing in blur.SPACINGS
        assert 0.0 <= measured.dense < 0.6 and 0.0 <= measured.sparse < 0.6
    finally:
        gain.forget("three films")
    assert gain.measured_blur("three films") is None


def test_the_blurs_share_lies_between_the_two_measured():
    g = gain.BlurGain(spacing=1.5, sparse=0.3, dense=0.1)
    assert g.at(gain.SPARSE_SPP) == pytest.approx(0.3)
    assert g.at(0.01) == pytest.approx(0.3)
    assert g.at(1.0) == pytest.approx(0.1) and g.at(2.0) == pytest.approx(0.1)
    assert 0.1 < g.at(0.7) < g.at(0.4) < 0.3


def test_auto_plans_the_blur_where_its_expected_error_is_the_least():
    """A 10 ms budget, 1000 pixels, a pass 10 ms: fill's waves trace 0.8 of
    a pass beside its 1.5 ms, the blur's as many beside its 1.5 ms.
    Measured to leave a fifth of fill's error (with the margin, 0.3), the
    blur is planned; measured to leave as much as fill, it is not; nor
    where it was not measured, nor where the budget traces more than
    BLUR_MAX_SPP samples a pixel."""
    pixels = 1000
    models = _models(paths=1e-5, filter=4e-6, fill=1.5e-6, blur=1.5e-6, oidn=1.0)
    helps = gain.BlurGain(1.5, 0.2, 0.2)
    method, why, _ = reconstruct.plan("auto", 0.01, pixels, models, None, helps)
    assert method == "blur" and "measured on this scene" in why and "against fill" in why
    hurts = gain.BlurGain(1.5, 1.0, 1.0)
    assert reconstruct.plan("auto", 0.01, pixels, models, None, hurts)[0] == "fill"
    assert reconstruct.plan("auto", 0.01, pixels, models)[0] == "fill"
    dense = _models(paths=1e-6, paths_features=1e-4, filter=4e-6, fill=1.5e-6, blur=1.5e-6,
                    oidn=1.0)                    # 8.5 samples a pixel
    assert reconstruct.plan("auto", 0.01, pixels, dense, None, helps)[0] == "fill"
    # Measured at more samples a pixel too, the blur is weighed there: as
    # good at 4 samples as at 1, it is planned; growing fast, not.
    flat = gain.Growth(filter=(1.0,) * 5, blur=0.2)
    assert reconstruct.plan("auto", 0.01, pixels, dense, None, helps, flat)[0] == "blur"
    steep = gain.Growth(filter=(1.0,) * 5, blur=0.8)       # with the margin, 1.2
    assert reconstruct.plan("auto", 0.01, pixels, dense, None, helps, steep)[0] == "fill"


def test_auto_weighs_the_blur_against_the_filter():
    """A 10 ms budget, 1000 pixels, a pass 5 ms: the blur's waves trace 1.8
    samples a pixel, the filter's 1.2 beside its 4 ms. A filter measured to
    leave 0.05 of fill's error (0.075 with the margin) from 1.2 beats a
    blur's 0.3 from 1.8; one measured at 0.3 (0.45) does not."""
    pixels = 1000
    models = _models(paths=5e-6, filter=4e-6, fill=1e-6, blur=1e-6, oidn=1.0)
    blurs = gain.BlurGain(1.5, 0.2, 0.2)
    assert reconstruct.plan("auto", 0.01, pixels, models, (0.05,) * 5, blurs)[0] == "filter"
    method, why, _ = reconstruct.plan("auto", 0.01, pixels, models, (0.3,) * 5, blurs)
    assert method == "blur" and "against the filter" in why


def test_the_blur_is_reserved_and_timed_by_the_model_of_its_film():
    """1000 pixels, a pass 10 ms: a 2.5 ms budget leaves time for about 0.2
    samples a pixel beside the blur from the traced pixels (0.5 ms), which
    is the model reserved; a 10 ms budget for about 0.95, too many for it,
    so the blur of the whole film (1 ms) is reserved, with the samples its
    time leaves. A render's blur of a sparse film teaches the sparse model
    only."""
    pixels = 1000
    models = _models(paths=1e-5, blur=1e-6, blur_sparse=5e-7)
    kind, seconds, samples = reconstruct.blur_cost(0.0025, pixels, models, 1.0)
    assert kind == "blur-sparse" and seconds == models(kind).reserve(pixels)
    assert samples == models("paths").lanes_within(0.0025 - seconds)
    assert 150 < samples < blur.FROM_SAMPLES_SPP * pixels
    kind, seconds, samples = reconstruct.blur_cost(0.01, pixels, models, 1.0)
    assert kind == "blur" and seconds == models(kind).reserve(pixels) > 1e-3
    assert samples == models("paths").lanes_within(0.01 - seconds) > 800
    rng = np.random.default_rng(2)
    sparse = (rng.random((25, 40)) < 0.1).astype(np.float32)
    tensor = rng.random((25, 40, 3)).astype(np.float32) * sparse[..., None]
    _, done = reconstruct.finish("blur", "blur", "asked for", tensor, sparse, None, 1.0, models,
                                 samples_per_pixel=0.1, blur_spacing=1.0)
    assert done.method == "blur" and set(done.times) == {"blur-sparse"}
    _, done = reconstruct.finish("blur", "blur", "asked for", tensor, sparse, None, 1.0, models,
                                 samples_per_pixel=1.0, blur_spacing=1.0)
    assert set(done.times) == {"blur"}


def test_the_planner_reserves_the_blur_and_no_fill():
    """The blur fills the holes itself: its time is reserved whatever the
    samples traced, and no fill's."""
    from timebound.planner import Planner
    pixels = 10_000
    p = Planner("blur-reserve", "deferred", 1 << 16, 1 << 16, deadline=1.0, pixels=pixels,
                reconstruction="blur")
    assert p.reserve_after(0) == p.reserve_after(pixels) == pytest.approx(
        cost("blur-reserve", "blur", pixels).reserve(pixels))


def test_a_render_blurs_and_a_blur_that_no_longer_fits_leaves_the_unbiased_estimate():
    """reconstruct='blur': the report says so, and the blur's time teaches
    its model; where its model says it no longer fits, the samples are
    traced and the unbiased estimate returned, with the reason."""
    import copy
    scene = plane_scene(res=24)
    pixels = 24 * 24
    for _ in range(2):                        # (compiles the blur's kernels and the waves')
        timebound.render(scene, budget=0.2, spp=64, reconstruct="blur")
    model = cost(scene_key(scene), "blur", pixels)
    saved = copy.copy(model)
    try:
        samples = model.samples
        result = timebound.render(scene, budget=0.2, spp=64, reconstruct="blur")
        assert result.report.reconstruction == "blur"
        assert model.samples == samples + 1
        assert np.isfinite(result.image).all() and (result.image > 0).all()
        model.fixed, model.samples = 10.0, 3                    # 10 s
        report = timebound.render(scene, budget=0.2, spp=64, reconstruct="blur").report
        assert report.samples_traced > 0 and report.reconstruction in ("fill", "none")
        assert "blur: no time left" in report.reconstruction_reason
    finally:
        model.__dict__.update(saved.__dict__)
        forget(scene_key(scene))


def test_a_blur_late_by_less_than_the_grace_still_runs():
    """After a last wave that ran late, the blur still runs if predicted to
    end within LATE_GRACE of the deadline, on a film with holes and on one
    with weight in every pixel, saying what it saved; predicted to end
    later, the unbiased estimate is kept (its holes left black where even
    the fill would end too late)."""
    from timebound.costmodel import LinearCost
    from timebound.planner import _costs
    import copy
    key = "late-blur"
    blur_s = 0.01
    rng = np.random.default_rng(3)
    try:
        _costs[(key, "fill")] = LinearCost(fixed=0.0, per_lane=blur_s / 1e4, samples=3)
        blur_model = cost(key, "blur", 10_000)
        saved = copy.copy(blur_model)
        blur_model.__dict__.update(LinearCost(fixed=0.0, per_lane=blur_s / 1e4,
                                              samples=3).__dict__)
        dense = np.ones((100, 100), np.float32)
        sparse = (rng.random((100, 100)) < 0.3).astype(np.float32)
        tensor = rng.random((100, 100, 3)).astype(np.float32)
        left = blur_s - reconstruct.LATE_GRACE / 2
        too_late = blur_s - 2 * reconstruct.LATE_GRACE
        image, done = reconstruct.finish("blur", "blur", "asked for", tensor * sparse[..., None],
                                         sparse, None, left, lambda kind: cost(key, kind, 10_000))
        assert done.method == "blur" and "holes left black cost more" in done.reason
        assert (image > 0).all()
        image, done = reconstruct.finish("blur", "blur", "asked for", tensor, dense, None, left,
                                         lambda kind: cost(key, kind, 10_000))
        assert done.method == "blur" and "the raw estimate cost more" in done.reason
        assert not np.array_equal(image, tensor)
        image, done = reconstruct.finish("blur", "blur", "asked for", tensor, dense, None,
                                         too_late, lambda kind: cost(key, kind, 10_000))
        assert done.method != "blur" and "blur: no time left" in done.reason
        assert np.array_equal(image, tensor)
        _, done = reconstruct.finish("blur", "blur", "asked for", tensor * sparse[..., None],
                                     sparse, None, too_late, lambda kind: cost(key, kind, 10_000))
        assert done.method == "none"
    finally:
        blur_model.__dict__.update(saved.__dict__)
        forget(key)
