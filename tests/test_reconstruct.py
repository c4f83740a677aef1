"""Reconstruction: the per-pixel features the waves record, the filter, OIDN,
and the ``auto`` choice."""

from __future__ import annotations

import numpy as np
import pytest

import mitsuba as mi
import timebound
from timebound import metrics, reconstruct
from timebound.film import block_weight
from timebound.integrators.features import LUMINANCE
from timebound.identity import scene_key
from timebound.planner import Planner, cost, film_key, forget

from conftest import shipped

ALBEDO = [0.3, 0.5, 0.7]


def plane_scene(res=16, emitter=False, rfilter="box"):
    """A camera 5 units in front of a large diffuse plane facing it, lit by
    a point light (or the plane glowing, which makes every sample equal)."""
    plane = {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale(50),
             "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": ALBEDO}}}
    if emitter:
        plane["emitter"] = {"type": "area", "radiance": {"type": "rgb", "value": [1.0, 2.0, 3.0]}}
    scene = {
        "type": "scene",
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0],
                                                              up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res,
                            "pixel_format": "rgb", "rfilter": {"type": rfilter}},
                   "sampler": {"type": "independent", "sample_count": 4}},
        "plane": plane,
    }
    if not emitter:
        scene["light"] = {"type": "point", "position": [1, 1, 3],
                          "intensity": {"type": "rgb", "value": 20}}
    return mi.load_dict(scene)


def test_every_camera_sample_counts_in_its_own_pixel():
    """A jitter within 2^-24 of one would round a sample's position up to
    the next pixel (at x in 256..511, one sample in 65K): a Gaussian film's
    statistics would count it there, and a pixel left with none."""
    scene = plane_scene(res=512, rfilter="gaussian")
    f = timebound.render(scene, spp=4, reconstruct="filter").features
    assert (f.samples == 4).all() and (f.hits == 4).all()


def test_features_hold_the_camera_rays_hits():
    result = timebound.render(plane_scene(), spp=4, reconstruct="filter")
    f = result.features
    assert f is not None
    np.testing.assert_allclose(f.albedo, np.broadcast_to(ALBEDO, f.albedo.shape), rtol=1e-5)
    np.testing.assert_allclose(f.normal, np.broadcast_to([0, 0, 1], f.normal.shape), atol=1e-5)
    assert (f.hits == 4).all() and (f.samples == 4).all()
    # The distance from the camera's near plane (0.01 in front of it) to a
    # plane 5 away: 4.99 at the centre, 4.99 / cos(angle) elsewhere.
    h, w = f.distance.shape
    assert f.distance[h // 2, w // 2] == pytest.approx(4.99, rel=1e-3)
    assert (f.distance >= 4.99 * (1 - 1e-5)).all()
    assert f.distance.max() <= 4.99 / np.cos(np.radians(15 * np.sqrt(2))) * (1 + 1e-5)


def test_moments_give_the_box_filtered_mean_and_the_variance_of_each_pixel():
    """With a box film the moments' mean is the film's estimate; with two
    samples per pixel, the variance of the mean is (y1 - y2)^2 / 4, where the
    first sample is what a 1-spp render of the same seed traces."""
    scene = plane_scene()
    two = timebound.render(scene, spp=2, seed=3, reconstruct="filter")
    one = timebound.render(scene, spp=1, seed=3, reconstruct="none")
    f = two.features
    np.testing.assert_allclose(f.mean, two.raw[..., :3], rtol=1e-5, atol=1e-7)
    y1 = one.image @ LUMINANCE
    mean = f.mean @ LUMINANCE
    y2 = 2 * mean - y1
    # The variance is a difference of float32 sums: exact up to their rounding.
    rounding = 8 * np.finfo(np.float32).eps * (y1 ** 2 + y2 ** 2)
    assert (np.abs(f.variance - (y1 - y2) ** 2 / 4) <= 1e-3 * f.variance + rounding).all()


def test_raw_is_the_image_without_reconstruction():
    scene = shipped("cornell-box.xml", res=24, spp=4)
    filtered = timebound.render(scene, spp=4, seed=1, reconstruct="filter")
    raw = timebound.render(scene, spp=4, seed=1, reconstruct="none")
    # The same samples (kernels that also record features may round apart).
    np.testing.assert_allclose(filtered.raw, raw.raw, rtol=1e-5, atol=1e-7)
    np.testing.assert_array_equal(raw.image, raw.raw[..., :3])
    assert not np.array_equal(filtered.image, raw.image)
    assert filtered.report.reconstruction == "filter"


def test_filter_leaves_a_noise_free_image_as_it_is():
    """Every sample of a glowing plane seen head-on is the same: no noise, so
    the variance-guided filter must not change a pixel."""
    scene = plane_scene(emitter=True)
    result = timebound.render(scene, spp=4, reconstruct="filter")
    np.testing.assert_allclose(result.image, result.raw[..., :3], rtol=1e-6)
    # No noise, up to the rounding of a difference of float32 sums.
    assert result.report.estimated_relmse < 16 * np.finfo(np.float32).eps


@pytest.mark.parametrize("method", ["filter", "oidn"])
def test_guided_methods_lower_the_error_of_a_noisy_render(method):
    if method == "oidn" and not reconstruct.oidn_available():
        pytest.skip("pyoidn is not installed")
    scene = shipped("cornell-box.xml", res=48, spp=4)
    ref = timebound.render(scene, spp=256, seed=99, reconstruct="none").image
    errors = {}
    for m in ("fill", method):
        image = timebound.render(scene, spp=2, seed=5, reconstruct=m).image
        assert np.isfinite(image).all()
        errors[m] = metrics.relmse(image, ref)
    assert errors[method] < 0.5 * errors["fill"], errors


def test_filter_fills_pixels_without_samples():
    """Ctrl-C after a first wave of 128 camera samples in random pixel order:
    most pixels are holes; the filter (and pull-push beyond its reach) fills
    every one from the traced ones."""
    from test_budget import _interrupt_after_first_wave
    scene = shipped("cornell-box.xml", res=32, spp=4)
    result = timebound.render(scene, spp=4, reconstruct="filter", policy="random",
                              wave_size=128, progress=_interrupt_after_first_wave())
    assert result.report.samples_traced == 128 and result.report.reconstruction == "filter"
    holes = ~result.coverage
    assert holes.mean() > 0.3
    assert (result.raw[holes][:, :3] == 0).all()
    image = result.image
    assert np.isfinite(image).all() and (image >= 0).all()
    # Filled from traced neighbours: as bright as they are, on average.
    assert image[holes].mean() > 0.5 * image[~holes].mean()
    # Filling them is timed apart: the model of that step learns it.
    pixels = holes.size
    done = reconstruct.finish("filter", "filter", "asked for", result.raw,
                              result.coverage.astype(np.float32), result.stats, 1.0,
                              lambda kind: cost(scene_key(scene), kind, pixels))[1]
    assert done.holes and "filter-holes" in done.times


def test_auto_without_a_deadline_is_the_unbiased_estimate():
    result = timebound.render(shipped("cornell-box.xml", res=16, spp=4), spp=4)
    assert result.report.reconstruction == "fill"
    assert "deadline" in result.report.reconstruction_reason
    assert result.features is None


def test_auto_drops_the_filter_when_there_is_no_noise():
    result = timebound.render(plane_scene(emitter=True), budget=5.0, spp=4)
    assert result.report.completed
    assert result.report.reconstruction == "fill"
    assert "below" in result.report.reconstruction_reason


def test_auto_under_a_deadline_reconstructs_a_noisy_image():
    scene = shipped("cornell-box.xml", res=32, spp=4)
    result = timebound.render(scene, budget=2.0, spp=2)
    assert result.report.reconstruction in reconstruct.GUIDED
    assert result.report.estimated_relmse > reconstruct.NOISE_FLOOR
    assert result.report.reconstruction_time > 0


def test_reconstruct_option_is_validated_everywhere():
    scene = plane_scene()
    with pytest.raises(ValueError, match="reconstruct: expected one of auto, none"):
        timebound.render(scene, spp=1, reconstruct="sharpen")
    with pytest.raises(RuntimeError, match="reconstruct: expected one of"):
        mi.load_dict({"type": "timebound", "reconstruct": "sharpen"})
    integrator = mi.load_dict({"type": "timebound", "reconstruct": "none"})
    assert integrator.options.reconstruct == "none"


def test_the_planner_reserves_the_reconstruction():
    pixels = 10_000
    for method in ("filter", "oidn"):
        p = Planner("reserve-test", "deferred", 1 << 16, 1 << 16, deadline=1.0, pixels=pixels,
                    reconstruction=method)
        assert p.reserve_after(pixels) == pytest.approx(
            cost("reserve-test", method, pixels).reserve(pixels))
        # and the holes' fill, the filter's own way where it is planned
        holes = "filter-holes" if method == "filter" else "fill"
        assert p.reserve_after(0) - p.reserve_after(pixels) == pytest.approx(
            cost("reserve-test", holes, pixels).reserve(pixels))
    none = Planner("reserve-test", "deferred", 1 << 16, 1 << 16, deadline=1.0, pixels=pixels,
                   reconstruction="none")
    assert none.reserve_after(0) == 0.0
    fill = Planner("reserve-test", "deferred", 1 << 16, 1 << 16, deadline=1.0, pixels=pixels)
    assert fill.reserve_after(pixels) == 0.0 and fill.reserve_after(0) > 0.0
    fill.covered = True           # a wide filter spread the first samples over every pixel
    assert fill.reserve_after(0) == 0.0


def test_each_film_size_has_its_own_reconstruction_cost_model():
    """The filter's and OIDN's cost per pixel is learnt per film size: a
    fixed part (launches, numpy's set-up) that weighs most on small films
    is otherwise taken as cost per pixel, and predictions for a small film
    fall after renders of a large one. The scene does not matter."""
    from timebound.planner import costs_of
    small, large = 16_384 + 1, 262_144 + 1          # (sizes no other test renders)
    try:
        for method in ("filter", "oidn"):
            before = cost("scene-a", method, small).predict(small)
            # A large film's measurements: 21 ms, 8e-8 s a pixel.
            for _ in range(5):
                cost("scene-a", method, large).update(large, 0.021)
            assert cost("scene-a", method, small).predict(small) == before
            assert cost("scene-b", method, large) is cost("scene-a", method, large)
            assert cost("scene-a", method, large).predict(large) == pytest.approx(0.021, rel=0.05)
            assert costs_of("scene-a", small)[method]["samples"] == 0
            assert costs_of("scene-a", large)[method]["samples"] == 5
            # A scene's waves keep models of their own.
            assert cost("scene-a", "paths", small) is not cost("scene-b", "paths", small)
    finally:
        from timebound.planner import _costs, film_key
        for key in [k for k in _costs if k[0] in (film_key(small), film_key(large))]:
            del _costs[key]
        forget("scene-a"), forget("scene-b")


def test_warm_up_measures_the_guided_methods_at_the_films_size():
    """auto plans from the filter's, OIDN's and the blur's models of this
    film's size: warm-up measures each there, whichever auto then picks,
    what the filter and the blur gain on the scene, and the time of filling
    the holes of a film cut short (a prior too low would keep the fill from
    ever running, so from ever being measured)."""
    from timebound import gain
    res = 56                                       # (a size no other test renders)
    scene = plane_scene(res=res)
    try:
        timebound.warmup(scene)
        methods = ("filter", "oidn") if reconstruct.oidn_available() else ("filter",)
        for method in methods + ("filter-level", "fill", "blur"):
            assert cost(scene_key(scene), method, res * res).samples >= 1, method
        measured = gain.measured(scene_key(scene))
        assert len(measured) == reconstruct.LEVELS and all(g >= 0 for g in measured)
        assert gain.measured_blur(scene_key(scene)) is not None
        growth = gain.measured_growth(scene_key(scene))
        assert len(growth.filter) == reconstruct.LEVELS and growth.blur >= 0
        assert (growth.oidn is not None) == reconstruct.oidn_available()
    finally:
        forget(scene_key(scene))
        gain.forget(scene_key(scene))


def test_the_filters_gain_is_measured_from_three_films():
    """On the Cornell box at one sample a pixel, the filter removes most of
    the noise, more with each level (against the 128x128 reference, five
    levels keep 0.10 of it, one 0.51)."""
    from timebound import gain
    scene = shipped("cornell-box.xml", res=48, spp=4)
    films = [timebound.render(scene, spp=1, seed=seed, reconstruct="filter")
             for seed in (1, 2, 3)]
    kernel = reconstruct.film_kernel(scene.sensors()[0].film().rfilter())
    try:
        measured = gain.calibrate("three films", films, kernel)
        assert measured[-1] < measured[0] < 1.0 and measured[-1] < 0.5
        assert gain.measured("three films") == measured
    finally:
        gain.forget("three films")


def test_the_shares_measured_at_more_samples_grow():
    """On the Cornell box, a reconstruction's bias stays while the noise
    falls: at GROWTH_SPP samples a pixel the filter with five levels keeps
    a larger share of fill's error than at one, and so does OIDN."""
    from timebound import gain
    scene = shipped("cornell-box.xml", res=48, spp=4)
    films = [timebound.render(scene, spp=1, seed=seed, reconstruct="filter")
             for seed in (1, 2, 3)]
    more = [timebound.render(scene, spp=gain.GROWTH_SPP, seed=seed, reconstruct="filter")
            for seed in (4, 5)]
    kernel = reconstruct.film_kernel(scene.sensors()[0].film().rfilter())
    try:
        at_one = gain.calibrate("five films", films, kernel, more)
        growth = gain.measured_growth("five films")
        assert at_one[-1] < growth.filter[-1] < 1.0
        if reconstruct.oidn_available():
            assert growth.oidn[0] < growth.oidn[1]
    finally:
        gain.forget("five films")
    assert gain.measured_growth("five films") is None


def test_the_noise2noise_gain_is_the_share_of_the_error_a_reconstruction_keeps():
    """Films x, y of an image t with independent Gaussian noise; a
    reconstruction of x keeping half its noise (a quarter of its variance)
    and adding a bias b: it keeps 0.25 + b^2 / sigma^2 of x's error. Bound:
    five standard errors of the estimate (the squares of Gaussians have
    twice their mean squared as variance)."""
    from timebound import gain
    rng = np.random.default_rng(7)
    shape = (200, 200, 3)
    t = rng.uniform(0.2, 1.0, shape)
    sigma, bias = 0.1, 0.05
    n1, n2 = rng.standard_normal(shape), rng.standard_normal(shape)
    x, y = t + sigma * n1, t + sigma * n2
    f = t + 0.5 * sigma * n1 + bias
    expected = 0.25 + bias ** 2 / sigma ** 2
    estimate = gain.noise2noise_gain(f, x, y, t)
    bound = 5 * 2 * (1 + expected) * np.sqrt(2 / t.size)
    assert abs(estimate - expected) < bound
    assert gain.noise2noise_gain(x, x, y, t) == pytest.approx(1.0, abs=bound)
    assert gain.noise2noise_gain(t, t, t, t) == 1.0          # no noise: nothing to gain


def test_a_filter_that_no_longer_fits_in_full_runs_the_levels_that_fit(monkeypatch):
    """Waves that overran leave less than the whole filter's time: the
    filter then runs the levels that fit (each dropped saves a level's
    time), asked for or for auto, and its time teaches the model of a level,
    not the whole filter's. Waves that took twice their model's time leave
    the levels that fit at twice theirs."""
    from timebound.costmodel import LinearCost
    result = timebound.render(shipped("cornell-box.xml", res=32, spp=4), spp=4,
                              reconstruct="filter")
    weights = np.ones(result.raw.shape[:2], np.float32)
    levels_run = []
    atrous = reconstruct.atrous
    monkeypatch.setattr(reconstruct, "atrous",
                        lambda guides, levels, stop_at=None: levels_run.append(levels)
                        or atrous(guides, levels))
    models = {"filter": LinearCost(fixed=0.010, per_lane=0.0, samples=3),
              "filter-level": LinearCost(fixed=0.002, per_lane=0.0, samples=3),
              "fill": LinearCost(fixed=0.0, per_lane=0.0, samples=3)}

    def finish(requested, time_left, pace=1.0):
        levels_run.clear()
        return reconstruct.finish(requested, "filter", "planned", result.raw, weights,
                                  result.stats, time_left, models.__getitem__,
                                  pace=pace)[1]
    for requested in ("filter", "auto"):
        # 3 ms short of the whole filter: two levels' time.
        done = finish(requested, 0.007)
        assert levels_run == [3] and done.method == "filter", requested
        assert "3 of 5 levels" in done.reason
        assert "filter" not in done.times and done.times["filter-level"] > 0
        done = finish(requested, 0.5)
        assert levels_run == [reconstruct.LEVELS] and "levels" not in done.reason
        assert {"filter", "filter-level"} <= set(done.times)
        done = finish(requested, 0.0005)    # not even one level fits
        assert levels_run == [] and done.method == "fill", requested
        # 14 ms: the whole filter at its model's pace; at twice it, 3 levels.
        finish(requested, 0.014)
        assert levels_run == [reconstruct.LEVELS], requested
        finish(requested, 0.014, pace=2.0)
        assert levels_run == [3], requested


def test_the_filter_stops_before_a_level_that_would_end_too_late():
    """Levels slower than their model stop the filter before the deadline:
    with no time left after the first level it runs that one only; with
    all the time in the world, all of them."""
    import math
    import time
    result = timebound.render(shipped("cornell-box.xml", res=32, spp=4), spp=4,
                              reconstruct="filter")
    kernel = reconstruct.film_kernel(mi.load_dict({"type": "gaussian"}))
    guides = reconstruct.Guides(result.raw[..., :3], result.stats, kernel)
    assert reconstruct.atrous(guides, 5, stop_at=time.perf_counter())[3] == 1
    assert reconstruct.atrous(guides, 5, stop_at=math.inf)[3] == 5
    assert reconstruct.atrous(guides, 3)[3] == 3


def test_the_filter_reserves_the_fill_of_pixels_without_their_own_sample():
    """The film's filter may cover every pixel with its neighbours' weight
    long before each has a sample of its own: the fill of the film is then
    not needed, but the filter still fills its holes."""
    pixels = 10_000
    for method, keeps_fill in (("filter", True), ("oidn", False)):
        p = Planner("reserve-test", "deferred", 1 << 16, 1 << 16, deadline=1.0, pixels=pixels,
                    reconstruction=method)
        p.covered = True
        assert (p.reserve_after(0) > p.reserve_after(pixels)) == keeps_fill


def test_the_planner_reserves_the_planned_levels_of_the_filter():
    """Two levels planned left out: the reserve is two levels' time less."""
    pixels = 9_999                      # (a film size no other test plans for)
    try:
        def reserve(left_out):
            return Planner("levels-test", "deferred", 1 << 16, 1 << 16, deadline=1.0,
                           pixels=pixels, reconstruction="filter",
                           filter_levels_left_out=left_out).reserve_after(pixels)
        level = cost("levels-test", "filter-level", pixels)
        assert reserve(0) - reserve(2) == pytest.approx(2 * 1.05 * level.predict(pixels))
    finally:
        forget(film_key(pixels))


def test_a_reconstruction_model_needs_the_film_size():
    """The filter's and OIDN's models are per film size: asked for one
    without it is a caller's mistake, not a model of a film of no pixels."""
    for kind in ("filter", "filter-level", "oidn"):
        with pytest.raises(ValueError, match="per film size"):
            cost("any-scene", kind)


def _models(**per_lane):
    """Cost models of the given kinds (seconds per lane, no fixed part;
    ``filter_level``: a level of the filter, free unless given;
    ``paths_features``: waves that record features, as ``paths`` unless
    given; ``filter_holes``: the holes a filter leaves filled, as ``fill``
    unless given)."""
    from timebound.costmodel import LinearCost
    per_lane = {"filter_level": 0.0, "filter_holes": per_lane.get("fill"), **per_lane}

    def model(kind):
        name = kind.replace("-", "_").replace("+", "_")
        return LinearCost(fixed=0.0, samples=3,
                          per_lane=per_lane.get(name, per_lane.get(name.split("_")[0])))
    return model


def test_auto_plans_the_filter_only_with_time_for_its_samples_and_their_holes():
    """A 10 ms budget, 1000 pixels, the filter 4 ms: planned where the rest
    traces enough of a pass, counting the time to fill the holes where the
    rest would not trace a whole pass; never below a quarter of a pass."""
    pixels = 1000
    fast = _models(paths=1e-6, filter=4e-6, fill=3e-6, oidn=1.0)      # a pass: 1 ms
    assert reconstruct.plan("auto", 0.01, pixels, fast)[0] == "filter"
    # A pass: 6 ms. After the filter and a 1 ms fill, 0.75 of a pass.
    slow = _models(paths=6e-6, filter=4e-6, fill=1e-6, oidn=1.0)
    assert reconstruct.plan("auto", 0.01, pixels, slow)[0] == "filter"
    # A pass: 10 ms. After the filter and a 4 ms fill, 0.15 of a pass.
    slower_fill = _models(paths=1e-5, filter=4e-6, fill=4e-6, oidn=1.0)
    method, why, _ = reconstruct.plan("auto", 0.01, pixels, slower_fill)
    assert method == "fill" and "would not trace 0.25 samples a pixel" in why


def test_a_share_grows_along_the_line_between_the_two_measured():
    """A bias that stays over a noise that falls: the share at one sample a
    pixel, the line between the two measured, and beyond GROWTH_SPP the
    same factor for every GROWTH_SPP times as many samples (a share
    measured to fall stays where it was measured)."""
    from timebound.gain import GROWTH_SPP, grown
    assert grown(0.1, 0.4, 0.5) == 0.1 and grown(0.1, 0.4, 1.0) == 0.1
    assert grown(0.1, 0.4, GROWTH_SPP) == pytest.approx(0.4)
    assert grown(0.1, 0.4, 1 + (GROWTH_SPP - 1) / 3) == pytest.approx(0.2)
    assert grown(0.1, 0.2, GROWTH_SPP ** 2) == pytest.approx(0.4)
    assert grown(0.1, 0.2, GROWTH_SPP ** 3) == pytest.approx(0.8)
    assert grown(0.1, 0.2, 2 * GROWTH_SPP) == pytest.approx(0.2 * 2 ** 0.5)
    assert grown(0.4, 0.1, 1 + (GROWTH_SPP - 1) / 2) == pytest.approx(0.25)
    assert grown(0.4, 0.1, 10 * GROWTH_SPP) == pytest.approx(0.1)


def test_the_filters_gain_grows_with_the_samples_as_measured():
    from timebound.gain import Growth
    growth = Growth(filter=(0.2,) * reconstruct.LEVELS, blur=0.1)
    measured = (0.1,) * reconstruct.LEVELS
    margin = reconstruct.GAIN_MARGIN
    assert reconstruct.filter_gain(5, 1.0, measured, growth) == pytest.approx(margin * 0.1)
    assert reconstruct.filter_gain(5, 4.0, measured, growth) == pytest.approx(margin * 0.2)
    assert reconstruct.filter_gain(5, 2.5, measured, growth) == pytest.approx(margin * 0.15)
    assert reconstruct.filter_gain(5, 16.0, measured, growth) == pytest.approx(margin * 0.4)
    assert reconstruct.filter_gain(5, 7.0, measured) == pytest.approx(margin * 0.1)


def test_auto_keeps_the_unbiased_estimate_where_the_noise_will_be_below_the_floor():
    """The rule that refuses a filter at the end of a render, applied at its
    start from the noise measured on the scene: one sample a pixel of relMSE
    0.5 over the samples of the budget (a pass 10 ms, 1000 pixels): at
    0.1 s about 10 samples a pixel (0.05), at 100 s about 10^4 (5e-5)."""
    from timebound.gain import Growth
    pixels = 1000
    models = _models(paths=1e-5, filter=4e-6, fill=1e-6, blur=1.0, oidn=2e-5)
    filter_gain = (0.2,) * reconstruct.LEVELS
    growth = Growth(filter=filter_gain, blur=1.0, noise=0.5)
    assert 0.5 / (models("paths").lanes_within(100.0) / pixels) < reconstruct.NOISE_FLOOR
    method, why, _ = reconstruct.plan("auto", 100.0, pixels, models, filter_gain, None, growth)
    assert method == "fill" and "predicted noise" in why
    method, why, _ = reconstruct.plan("auto", 0.1, pixels, models, filter_gain, None, growth)
    assert method != "fill" and "predicted noise" not in why


def test_auto_weighs_oidn_by_its_measured_share():
    """A 0.1 s budget, 1000 pixels, a pass 10 ms: OIDN (20 ms) and the
    filter that backs it (4 ms) leave time for about 7.6 samples a pixel,
    the filter alone for about 9.6. Measured
    to leave 0.05 of fill's error (0.075 with the margin) where the filter
    leaves 0.2 (0.3), OIDN is planned; measured at 0.5 (0.75), the filter,
    saying why. Not measured, OIDN fits 30% of the budget: planned."""
    from timebound.gain import Growth
    if not reconstruct.oidn_available():
        pytest.skip("pyoidn is not installed")
    pixels = 1000
    models = _models(paths=1e-5, filter=4e-6, fill=1e-6, blur=1.0, oidn=2e-5)
    filter_gain = (0.2,) * reconstruct.LEVELS
    good = Growth(filter=filter_gain, blur=1.0, oidn=(0.05, 0.05))
    method, why, _ = reconstruct.plan("auto", 0.1, pixels, models, filter_gain, None, good)
    assert method == "oidn" and "less error than filter" in why
    poor = Growth(filter=filter_gain, blur=1.0, oidn=(0.5, 0.5))
    method, why, _ = reconstruct.plan("auto", 0.1, pixels, models, filter_gain, None, poor)
    assert method == "filter" and "more error than filter" in why
    method, why, _ = reconstruct.plan("auto", 0.1, pixels, models, filter_gain)
    assert method == "oidn" and "fit 30%" in why
    # Not where the free cores changed before the render.
    method, why, _ = reconstruct.plan("auto", 0.1, pixels, models, filter_gain, None, good,
                                      cores_changed=True)
    assert method == "filter" and "the free cores changed" in why
    # OIDN at 60 ms leaves 36 ms: 3.6 samples a pixel, more than the one
    # its share was measured at. Weighed, it may take 70% of the budget;
    # not weighed, 30%; weighed, not where the rest traces under one
    # sample a pixel (a pass of 100 ms: 0.36 samples).
    slow = _models(paths=1e-5, filter=4e-6, fill=1e-6, blur=1.0, oidn=6e-5)
    method, why, _ = reconstruct.plan("auto", 0.1, pixels, slow, filter_gain, None, good)
    assert method == "oidn" and "less error than filter" in why
    method, why, _ = reconstruct.plan("auto", 0.1, pixels, slow, filter_gain)
    assert method == "filter" and "did not fit 30%" in why
    slow_pass = _models(paths=1e-4, filter=4e-6, fill=1e-6, blur=1.0, oidn=6e-5)
    method, why, _ = reconstruct.plan("auto", 0.1, pixels, slow_pass, filter_gain, None, good)
    assert method != "oidn" and "would not trace 1 sample a pixel" in why


def test_the_filters_gain_fades_on_sparse_films():
    """From half a sample a pixel the filter's gain is FILTER_GAIN; below,
    it fades towards none. A 10 ms budget, 1000 pixels, the filter 4 ms, a
    pass 10 ms: after the filter and a 0.5 ms fill of the holes, half a
    pass, where fill's waves would trace 0.9 of one: the gain there (0.43)
    is worth those samples; with a 3 ms fill, a quarter of a pass against
    0.65, it is not (0.85)."""
    full = reconstruct.FILTER_FULL_SPP
    assert reconstruct.filter_gain(5, full) == pytest.approx(reconstruct.FILTER_GAIN[4])
    assert reconstruct.filter_gain(5, 2 * full) == pytest.approx(reconstruct.FILTER_GAIN[4])
    assert reconstruct.filter_gain(5, 0.0) == 1.0
    assert (reconstruct.FILTER_GAIN[4] < reconstruct.filter_gain(5, 0.8 * full)
            < reconstruct.filter_gain(5, 0.5 * full) < 1.0)
    pixels = 1000
    quick_fill = _models(paths=1e-5, filter=4e-6, fill=0.5e-6, oidn=1.0)
    assert reconstruct.plan("auto", 0.01, pixels, quick_fill)[0] == "filter"
    slow_fill = _models(paths=1e-5, filter=4e-6, fill=3e-6, oidn=1.0)
    method, why, _ = reconstruct.plan("auto", 0.01, pixels, slow_fill)
    assert method == "fill" and "more error than it removes" in why


def test_auto_plans_the_filter_only_where_it_is_worth_the_samples_it_costs():
    """A 10 ms budget, 1000 pixels: fill's waves trace 10 samples a pixel.
    Waves that record features at 4 times their cost leave 1.4 beside the
    filter's 4 ms: a seventh of fill's samples, more error than the
    filter's levels remove (they leave up to 0.38-0.58 of fill's error at
    equal samples); at 1.2 times their cost, 4.6 a pixel: the filter."""
    pixels = 1000
    costly = _models(paths=1e-6, paths_features=4e-6, filter=4e-6, fill=1e-6, oidn=1.0)
    method, why, _ = reconstruct.plan("auto", 0.01, pixels, costly)
    assert method == "fill" and "more error than it removes" in why
    cheaper = _models(paths=1e-6, paths_features=1.2e-6, filter=4e-6, fill=1e-6, oidn=1.0)
    assert reconstruct.plan("auto", 0.01, pixels, cheaper)[::2] == ("filter", 5)
    # On a scene where the filter was measured to keep a twentieth of the
    # error (GAIN_MARGIN times: 0.075), a seventh of fill's samples is worth it.
    method, why, _ = reconstruct.plan("auto", 0.01, pixels, costly, (0.05,) * 5)
    assert method == "filter" and "measured on this scene" in why
    assert reconstruct.plan("auto", 0.01, pixels, costly, (0.2,) * 5)[0] == "fill"


def test_auto_plans_the_most_levels_of_the_filter_that_fit():
    """A 10 ms budget, 1000 pixels: the whole filter (6 ms) is more than
    half of it, three of its five levels (4 ms, with the 5% margin 4.2 ms)
    are not; where the levels cost nothing, whatever is left out, no level
    fits."""
    pixels = 1000
    short = _models(paths=1e-6, filter=6e-6, filter_level=1e-6, fill=1e-6, oidn=1.0)
    method, why, levels = reconstruct.plan("auto", 0.01, pixels, short)
    assert (method, levels) == ("filter", 3) and "3 of 5 levels" in why
    assert reconstruct.plan("auto", 0.02, pixels, short)[::2] == ("filter", 5)
    method, why, _ = reconstruct.plan("auto", 0.01, pixels, _models(paths=1e-6, filter=6e-6,
                                                                     fill=1e-6, oidn=1.0))
    assert method == "fill" and "with one level" in why


def test_auto_plans_the_levels_of_least_error_where_they_were_measured():
    """A 20 ms budget, 1000 pixels: every level fits. Measured to leave
    less of fill's error with two levels than with five (as on
    ``sc98.dat``), two are planned, their samples beside the shorter
    filter more too; measured falling with the levels, all five; not
    measured, the most that fit."""
    pixels = 1000
    models = _models(paths=1e-6, filter=6e-6, filter_level=1e-6, fill=1e-6, oidn=1.0)
    two_best = (0.3, 0.2, 0.22, 0.24, 0.26)
    method, why, levels = reconstruct.plan("auto", 0.02, pixels, models, two_best)
    assert (method, levels) == ("filter", 2) and "2 of 5 levels" in why
    falling = (0.3, 0.2, 0.15, 0.12, 0.1)
    assert reconstruct.plan("auto", 0.02, pixels, models, falling)[::2] == ("filter", 5)
    assert reconstruct.plan("auto", 0.02, pixels, models)[::2] == ("filter", 5)


def test_a_first_wave_is_traced_even_where_it_leaves_no_time_to_fill():
    """Where keeping the fill's time would leave no wave, the first wave is
    traced without it (samples beat none); a later wave is not."""
    from timebound.planner import MIN_WAVE
    from timebound.costmodel import LinearCost
    pixels = 100_000
    p = Planner("first-wave-test", "deferred", 1 << 16, 1 << 16, deadline=1.0, pixels=pixels,
                reconstruction="fill", whole_paths=True)
    p.paths = LinearCost(fixed=0.0, per_lane=1e-6, samples=3)
    p.finish = LinearCost(fixed=0.0, per_lane=0.0, samples=3)
    p.fill = LinearCost(fixed=0.01, per_lane=0.0, samples=3)      # 10 ms
    first = p.plan(0, 0, 0.0105, remaining=pixels, next_rank=0)
    assert first.lanes >= MIN_WAVE
    assert p.plan(0, 0, 0.0105, remaining=pixels, next_rank=first.lanes).lanes == 0
    # With time for both, the fill's is kept.
    assert (p.plan(0, 0, 0.020, remaining=pixels, next_rank=0).lanes
            == p.paths.lanes_within(0.020 - p.fill.reserve(pixels)))


def test_fill_times_teach_the_fills_model():
    """A fill's time teaches the fill's model; an empty film, whose fill
    does nothing, does not; a filter that filled holes does not teach the
    filter's, but the time it took to fill them teaches the model of that
    step."""
    from types import SimpleNamespace
    from timebound.scheduler import _learn_reconstruction
    key, pixels = "learn-fill-test", 1000
    p = Planner(key, "deferred", 1 << 16, 1 << 16, deadline=1.0, pixels=pixels)
    try:
        def learn(share, **times):
            covered = np.zeros(pixels, bool)
            covered[:int(share * pixels)] = True
            done = SimpleNamespace(times=times, cold=False, holes=share < 1.0)
            _learn_reconstruction(p, done, covered)
            return {kind: cost(key, kind, pixels).samples
                    for kind in ("fill", "filter", "filter-holes")}
        def samples(fill, filter, holes):
            return {"fill": fill, "filter": filter, "filter-holes": holes}
        assert learn(0.05, fill=0.001) == samples(1, 0, 0)
        assert learn(0.5, fill=0.002) == samples(2, 0, 0)
        assert learn(0.0, fill=0.0) == samples(2, 0, 0)
        assert learn(0.5, filter=0.003, **{"filter-holes": 0.001}) == samples(2, 0, 1)
        assert learn(1.0, filter=0.003) == samples(2, 1, 1)
    finally:
        forget(key), forget(film_key(pixels))


def test_a_first_wave_is_traced_even_where_the_guided_method_leaves_no_time():
    """Where the filter's time leaves no first wave, that wave is traced
    without it; a later wave keeps it."""
    from timebound.planner import MIN_WAVE
    from timebound.costmodel import LinearCost
    pixels = 100_000
    p = Planner("first-wave-test", "deferred", 1 << 16, 1 << 16, deadline=1.0, pixels=pixels,
                reconstruction="filter", whole_paths=True)
    p.paths = LinearCost(fixed=0.0, per_lane=1e-6, samples=3)
    p.finish = LinearCost(fixed=0.0, per_lane=0.0, samples=3)
    p.fill = LinearCost(fixed=0.0, per_lane=0.0, samples=3)
    p.guided = [LinearCost(fixed=0.02, per_lane=0.0, samples=3)]       # 20 ms
    first = p.plan(0, 0, 0.0105, remaining=pixels, next_rank=0)
    assert first.lanes >= MIN_WAVE
    assert p.plan(0, 0, 0.0105, remaining=pixels, next_rank=first.lanes).lanes == 0


def test_an_asked_for_filter_that_no_longer_fits_leaves_the_unbiased_estimate():
    """reconstruct='filter' under a deadline the filter cannot keep: the
    samples are traced and the unbiased estimate returned, with the reason."""
    import copy
    scene = plane_scene()
    model = cost(scene_key(scene), "filter", 16 * 16)
    saved = copy.copy(model)
    try:
        model.fixed, model.samples = 10.0, 3                    # 10 s
        report = timebound.render(scene, budget=0.2, spp=64, reconstruct="filter").report
        assert report.samples_traced > 0
        assert report.reconstruction in ("fill", "none")
        assert "asked for, no time left" in report.reconstruction_reason
        model.fixed = 0.0
        report = timebound.render(scene, budget=0.2, spp=64, reconstruct="filter").report
        assert report.reconstruction == "filter"
    finally:
        model.__dict__.update(saved.__dict__)
        forget(scene_key(scene))


def test_the_film_is_covered_once_every_pixel_has_weight():
    from timebound.film import block_covers_film
    for rfilter, covered in (("box", False), ("gaussian", True)):
        film = mi.load_dict({"type": "hdrfilm", "width": 8, "height": 6,
                             "rfilter": {"type": rfilter}})
        film.prepare([])
        block = film.create_block()
        assert not block_covers_film(block, 8, 6)
        # One sample in every other pixel of every other row: a box filter
        # leaves the others empty, a Gaussian (radius 2) reaches them all.
        y, x = np.mgrid[0:6:2, 0:8:2]
        pos = mi.Point2f(x.ravel() + 0.5, y.ravel() + 0.5)
        block.put(pos, mi.Color0f(), mi.Color3f(1.0), 1.0, 1.0, True)
        assert block_covers_film(block, 8, 6) == covered


@pytest.mark.parametrize("rfilter", [{"type": "box"}, {"type": "tent"}, {"type": "gaussian"},
                                     {"type": "gaussian", "stddev": 1.3}])
def test_one_sample_reaches_at_most_its_footprint(rfilter):
    """The bound that spares the coverage check of sparse waves: samples
    at random positions (on pixel edges and centres too) each give weight
    to at most sample_footprint pixels, and some reach that many at least
    a quarter of it (a bound that says nothing would spare nothing)."""
    from timebound.film import sample_footprint
    film = mi.load_dict({"type": "hdrfilm", "width": 16, "height": 16, "rfilter": rfilter})
    bound = sample_footprint(film.rfilter())
    rng = np.random.default_rng(4)
    positions = np.concatenate([rng.uniform(4, 12, (40, 2)), [[8.0, 8.0], [8.5, 8.5], [8.0, 8.5]]])
    reached = []
    for x, y in positions:
        film.prepare([])
        block = film.create_block()
        block.put(mi.Point2f(float(x), float(y)), mi.Color0f(), mi.Color3f(1.0), 1.0, 1.0, True)
        reached.append(int((block_weight(block, 16, 16).numpy() > 0).sum()))
    assert max(reached) <= bound and max(reached) >= bound / 4


def test_auto_refuses_a_reconstruction_that_moves_the_image_more_than_the_noise(monkeypatch):
    """A filter that doubles the image adds far more bias than it removes
    noise: auto must notice from the estimated noise and keep the unbiased
    estimate."""
    monkeypatch.setattr(reconstruct, "atrous",
                        lambda guides, levels, stop_at=None: (2.0 * guides.mean, None, 0.0, levels))
    monkeypatch.setattr(reconstruct, "oidn_available", lambda: False)
    scene = shipped("cornell-box.xml", res=32, spp=4)
    result = timebound.render(scene, budget=5.0, spp=16)
    r = result.report
    assert r.reconstruction == "fill" and "moved the image" in r.reconstruction_reason
    np.testing.assert_array_equal(result.image, result.raw[..., :3])


def test_auto_falls_back_from_oidn_to_the_filter(monkeypatch):
    if not reconstruct.oidn_available():
        pytest.skip("pyoidn is not installed")
    monkeypatch.setattr(reconstruct, "denoise_oidn", lambda guides: 3.0 * guides.image(guides.mean))
    monkeypatch.setattr(reconstruct, "plan",
                        lambda *a: ("oidn", "planned by the test", reconstruct.LEVELS))
    scene = shipped("cornell-box.xml", res=32, spp=4)
    r = timebound.render(scene, budget=5.0, spp=16).report
    assert r.reconstruction == "filter" and "oidn moved the image" in r.reconstruction_reason


def test_estimated_noise_matches_the_error_of_the_raw_image():
    """The estimate is the expected relMSE of the raw image's noise: at a
    few dozen samples per pixel (own-pixel variances) it must agree with the
    error measured against a converged render within the spread of a
    variance estimate (a few per cent over ~500 pixels, two-fold at most)."""
    scene = shipped("cornell-box.xml", res=24, spp=4)
    ref = timebound.render(scene, spp=2048, seed=7, reconstruct="none").image
    r = timebound.render(scene, spp=32, seed=8, reconstruct="filter")
    measured = metrics.relmse(r.raw[..., :3], ref)
    assert 0.5 < r.report.estimated_relmse / measured < 2.0


def test_a_hole_takes_one_side_of_an_edge_not_a_blend():
    """A bright band (a light) above a dark wall, holes in both and on the
    edge between them: each hole with three known neighbours or more takes
    the median one, so a hole on the wall beside the light stays dark;
    pull-push fills a hole with fewer; known pixels are kept."""
    h, w = 6, 8
    image = np.full((h, w, 3), 0.5, np.float32)
    image[:2] = 20.0                                  # the light
    known = np.ones((h, w), bool)
    known[2, 3] = False     # on the wall, under the light: 3 bright, 5 dark neighbours
    known[1, 5] = False     # in the light: 5 bright, 3 dark neighbours
    known[5, 0] = known[5, 1] = known[4, 0] = known[4, 1] = False   # a corner: 2 known
    flat = image.reshape(-1, 3)
    out = reconstruct.fill_holes(mi.Color3f(flat.T), mi.Bool(known.ravel()), (h, w))
    assert out[2, 3].tolist() == [0.5] * 3
    assert out[1, 5].tolist() == [20.0] * 3
    np.testing.assert_allclose(out[5, 0], 0.5, rtol=1e-5)        # pull-push of dark wall
    assert (out[known] == image[known]).all()


def test_the_filter_fills_the_holes_of_a_half_traced_image_as_well_as_it_filters():
    """Half the pixels traced (a first wave of the spread order, then
    Ctrl-C): the holes, filled from the filtered pixels around them, come
    out within twice the error of the traced pixels, and the whole image
    below the error of filling the holes of the raw estimate."""
    from test_budget import _interrupt_after_first_wave
    scene = shipped("env-lit.xml", res_x=48, res_y=36)
    ref = timebound.render(scene, spp=256, seed=99, reconstruct="none").image[..., :3]
    half = 48 * 36 // 2
    images = {}
    for method in ("fill", "filter"):
        result = timebound.render(scene, spp=4, seed=3, reconstruct=method, wave_size=half,
                                  progress=_interrupt_after_first_wave())
        assert result.report.samples_traced == half
        images[method] = result.image[..., :3]
    own = result.features.samples > 0
    assert 0.4 < own.mean() < 0.6
    error = ((images["filter"] - ref) ** 2 / (ref ** 2 + 0.01)).mean(axis=-1)
    assert np.median(error[~own]) < 2 * np.median(error[own])
    assert metrics.relmse(images["filter"], ref) < metrics.relmse(images["fill"], ref)


def test_warmup_compiles_the_kernel_that_fills_a_filters_holes(monkeypatch):
    """Only a filter on a first pass cut short fills holes, which warm-up
    renders never do: :func:`reconstruct.compile_hole_filling` compiles the
    very kernel such a render launches."""
    import drjit as dr
    from test_budget import _interrupt_after_first_wave

    def launched(run):
        """The hash of the largest kernel ``run`` launches (the others copy
        arrays out to numpy, one per image size: a filter without holes
        launches them too)."""
        dr.kernel_history()
        run()
        kernels = [e for e in dr.kernel_history() if e["type"] == dr.KernelType.JIT]
        return max(kernels, key=lambda e: e["operation_count"])["hash"]
    with dr.scoped_set_flag(dr.JitFlag.KernelHistory, True):
        ahead = launched(reconstruct.compile_hole_filling)
        in_render = []
        fill = reconstruct.fill_holes

        def recorded(*args):
            in_render.append(launched(lambda: in_render.append(fill(*args))))
            return in_render[-2]
        monkeypatch.setattr(reconstruct, "fill_holes", recorded)
        scene = shipped("cornell-box.xml", res=32)
        result = timebound.render(scene, spp=4, reconstruct="filter", wave_size=300,
                                  progress=_interrupt_after_first_wave())
    assert result.report.samples_traced == 300 and len(in_render) == 2
    assert in_render[1] == ahead


def test_a_guided_result_keeps_well_sampled_pixels_within_reach_of_their_estimate():
    from types import SimpleNamespace
    film = np.full((4, 3), 0.5, np.float32)
    image = np.array([[0.52] * 3, [2.0] * 3, [2.0] * 3, [0.0] * 3], np.float32)
    # Reach 0.1 in luminance for pixels 0, 1 and 3; pixel 2 has too few samples.
    guides = SimpleNamespace(reach=mi.Float([0.1, 0.1, np.inf, 0.1]), film=mi.Color3f(film.T))
    out = np.array(reconstruct.within_reach(mi.Color3f(image.T), guides)).T
    y = out @ LUMINANCE
    assert np.array_equal(out[0], image[0])      # within reach: untouched
    assert y[1] == pytest.approx(0.6, rel=1e-5)   # brought back to 0.5 + 0.1
    assert np.array_equal(out[2], image[2])      # too few samples to judge
    assert np.array_equal(out[3], film[3])       # black result: the estimate
    unbounded = SimpleNamespace(reach=mi.Float([np.inf] * 4), film=guides.film)
    same = np.array(reconstruct.within_reach(mi.Color3f(image.T), unbounded)).T
    assert np.array_equal(same, image)


def test_the_change_counts_only_pixels_with_samples():
    """relative_change is the relMSE of the result against the film over
    the pixels with samples of their own, the darker value standing for
    the reference."""
    from types import SimpleNamespace
    film = np.array([[1.0] * 3, [0.0] * 3, [0.2] * 3], np.float32)
    image = np.array([[1.1] * 3, [5.0] * 3, [0.1] * 3], np.float32)
    guides = SimpleNamespace(film=mi.Color3f(film.T),
                             noise=mi.Vector2f([0.0, 0.0, 0.0], [1.0, 0.0, 1.0]))
    change = reconstruct.relative_change(mi.Color3f(image.T), guides)
    expected = (0.1 ** 2 / (1.0 + 0.01) + 0.1 ** 2 / (0.01 + 0.01)) / 2
    assert change == pytest.approx(expected, rel=1e-5)


def test_holes_are_left_black_when_filling_them_no_longer_fits():
    """The unbiased estimate skips a fill predicted to end more than
    LATE_GRACE after the deadline (asked for, or as auto's fallback), runs
    one predicted to end within it, saying by how much, and fills where it
    fits."""
    from timebound.costmodel import LinearCost
    from timebound.planner import _costs
    key = "no-time-to-fill"
    fill_s = 0.01
    try:
        _costs[(key, "fill")] = LinearCost(fixed=0.0, per_lane=fill_s / 1e5, samples=3)
        weights = np.zeros((100, 1000), np.float32)
        weights[:, :10] = 1.0
        tensor = np.ones((100, 1000, 3), np.float32) * weights[..., None]
        too_late = fill_s - 2 * reconstruct.LATE_GRACE
        image, done = reconstruct.finish("fill", "fill", "asked for", tensor, weights, None,
                                         too_late, lambda kind: cost(key, kind))
        assert done.method == "none" and "no time left" in done.reason
        assert np.array_equal(image, tensor)
        _, done = reconstruct.finish("auto", "fill", "planned", tensor, weights, None,
                                     too_late, lambda kind: cost(key, kind))
        assert done.method == "none"
        # (the time finish takes before it decides counts against the grace)
        image, done = reconstruct.finish("auto", "fill", "planned", tensor, weights, None,
                                         fill_s - reconstruct.LATE_GRACE / 2,
                                         lambda kind: cost(key, kind))
        assert done.method == "fill" and "after the deadline" in done.reason
        assert (image > 0).all()
        _, done = reconstruct.finish("auto", "fill", "planned", tensor, weights, None,
                                     0.5, lambda kind: cost(key, kind))
        assert done.method == "fill" and "after the deadline" not in done.reason
    finally:
        forget(key)
