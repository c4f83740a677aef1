"""With no budget, timebound converges to what Mitsuba's path converges to."""

import numpy as np
import pytest

import mitsuba as mi
import timebound

from conftest import compare_means, envmap_scene, mirror_glass_scene, per_seed_means, shipped

SEEDS = range(8)
SPP = 32


def _timebound_stack(scene, **options):
    return per_seed_means(lambda s: timebound.render(scene, spp=SPP, seed=s, **options).image,
                          SEEDS)


def _path_stack(scene, integrator):
    return per_seed_means(lambda s: mi.render(scene, integrator=integrator, spp=SPP,
                                              seed=1000 + s), SEEDS)


CASES = {
    "cornell-box (area light)": (lambda: shipped("cornell-box.xml", res=24), 8),
    "mirror, glass, point and spot lights": (lambda: mi.load_dict(mirror_glass_scene()), 8),
    "environment and sun, rgba film, box filter": (lambda: shipped("env-lit.xml", res_x=24,
                                                                    res_y=18), 6),
    "environment map, rough plastic": (lambda: mi.load_dict(envmap_scene()), 6),
    "metals only, light panel, sky": (lambda: shipped("mirror-room.xml", res=24), 8),
    "two point lights, checker textures": (lambda: shipped("two-spheres.xml", res_x=24,
                                                            res_y=18), 8),
}


@pytest.mark.parametrize("case", CASES)
@pytest.mark.parametrize("shadows", ["deferred", "immediate"])
def test_converges_to_path(case, shadows, path_integrator):
    make, max_depth = CASES[case]
    scene = make()
    ours = _timebound_stack(scene, max_depth=max_depth, shadows=shadows)
    theirs = _path_stack(scene, path_integrator(max_depth))
    assert np.isfinite(ours).all()
    same, figures = compare_means(ours, theirs)
    assert same, figures


@pytest.mark.parametrize("case", ["two point lights, checker textures",
                                  "environment and sun, rgba film, box filter"])
def test_the_cases_of_several_lights_sample_them_by_measured_shares(case):
    """So that the test above holds for the default light sampling, not
    only for the scene's own choice."""
    scene = CASES[case][0]()
    assert timebound.render(scene, spp=1).report.light_shares is not None


def test_the_comparison_detects_a_different_estimator(path_integrator):
    """The statistical test has power: cutting paths at depth 2 (direct light
    only) is caught on the Cornell box."""
    scene = shipped("cornell-box.xml", res=24)
    ours = _timebound_stack(scene, max_depth=2)
    theirs = _path_stack(scene, path_integrator(8))
    same, figures = compare_means(ours, theirs)
    assert not same, figures


def test_hide_emitters_matches_path(path_integrator):
    scene = shipped("cornell-box.xml", res=24)
    ours = _timebound_stack(scene, max_depth=8, hide_emitters=True)
    theirs = _path_stack(scene, path_integrator(8, hide_emitters=True))
    same, figures = compare_means(ours, theirs)
    assert same, figures


def test_deferred_and_immediate_agree_to_float_precision():
    """Same seed, same random numbers: deferring a shadow ray only moves when
    its light joins the path, so the two images differ by rounding alone."""
    scene = mi.load_dict(mirror_glass_scene())
    a = timebound.render(scene, spp=8, seed=3, shadows="deferred").image
    b = timebound.render(scene, spp=8, seed=3, shadows="immediate").image
    assert np.abs(a - b).max() <= 1e-5 * max(1.0, float(np.abs(b).max()))
    assert np.abs(b).max() > 0


@pytest.mark.parametrize("case", ["cornell-box (area light)",
                                  "environment and sun, rgba film, box filter"])
def test_adaptive_sampling_converges_to_path(case, path_integrator):
    """``adaptive`` gives noisy pixels more samples, each weighing 1/m of
    the m its pixel takes in a pass: under a Gaussian filter, whose pixels
    also take their neighbours' samples, those weights keep the image that
    of even sampling (with a box filter any counts would)."""
    make, max_depth = CASES[case]
    scene = make()
    ours = _timebound_stack(scene, max_depth=max_depth, policy="adaptive")
    theirs = _path_stack(scene, path_integrator(max_depth))
    same, figures = compare_means(ours, theirs)
    assert same, figures
