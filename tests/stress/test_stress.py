"""Scenes built to break things, rendered to completion at a small size.

Invariants checked on each, in both shadow modes: no NaN or Inf; no pixel
below zero by more than a relative 1e-6 once all work is done; deferred and
immediate agree to float precision in every pixel (same seed, same random
numbers), however bright the light whose shadow rays were deferred. On the
scenes of sidedness and grazing angles, the converged image also agrees
with Mitsuba's ``path``.
"""

import numpy as np
import pytest

import mitsuba as mi
import timebound
from timebound.accumulation import radiance_per_sample
from timebound.stress import (CASES, nan_texture, render_both_shadow_modes, room_beside_a_sun,
                              table_lit_from_above)


@pytest.mark.parametrize("policy", ["weight", "paths"])
@pytest.mark.parametrize("case", CASES)
def test_invariants(case, policy):
    make, max_depth = CASES[case]
    scene = mi.load_dict(make())
    images = {}
    for shadows, result in render_both_shadow_modes(scene, policy, max_depth).items():
        image = np.asarray(result.tensor)
        assert np.isfinite(image).all() and np.isfinite(result.raw).all(), (case, shadows)
        assert result.report.completed
        scale = max(float(np.abs(image).max()), 1e-30)
        assert image.min() >= -1e-6 * scale, (case, shadows, float(image.min()))
        images[shadows] = image
    # Per pixel: a dim pixel beside a bright one must keep its own digits.
    deferred, immediate = images["deferred"], images["immediate"]
    assert (np.abs(deferred - immediate) <= 1e-5 * np.abs(immediate)).all(), case


def test_deferred_light_is_not_lost_beside_a_far_brighter_one():
    """Every shadow ray towards a sun 1e12 times the lamp is blocked: the
    renderer's deferred radiance equals float64's to float32 rounding, while
    adding the sun's light at once and subtracting it loses a third of the
    image (so the comparison can tell)."""
    scene = mi.load_dict(room_beside_a_sun(1e12, res=16))
    exact, _ = radiance_per_sample(scene, take_back=False, float64=True)
    ours, _ = radiance_per_sample(scene, take_back=False, float64=False)
    subtracted, _ = radiance_per_sample(scene, take_back=True, float64=False)
    assert exact.max() > 0
    assert np.abs(ours - exact).max() <= 1e-6 * exact.max()
    assert subtracted.mean() < 0.9 * exact.mean()


@pytest.mark.parametrize("policy", ["weight", "paths"])
@pytest.mark.parametrize("case", [c for c in CASES if c != "NaN in a reflectance texture"])
def test_converges_to_path(case, policy):
    """Each case against Mitsuba's ``path`` (not the NaN texture: ``path``
    lets the NaN into its pixels, which the guards keep out of ours)."""
    from conftest import compare_means, per_seed_means
    make, max_depth = CASES[case]
    scene = mi.load_dict(make())
    path = mi.load_dict({"type": "path", "max_depth": max_depth})
    ours = per_seed_means(lambda s: timebound.render(scene, spp=16, seed=s, policy=policy,
                                                     max_depth=max_depth).image, range(8))
    theirs = per_seed_means(lambda s: mi.render(scene, integrator=path, spp=16, seed=100 + s),
                            range(8))
    same, figures = compare_means(ours, theirs)
    assert same, (case, figures)


def test_an_occluded_region_is_dark():
    """Under a table lit from above, no light leaks through the top."""
    scene = mi.load_dict(table_lit_from_above())
    for policy in ("weight", "paths"):
        image = timebound.render(scene, spp=16, seed=2, policy=policy, max_depth=2).image
        under = image[24:, 8:24]      # the floor under the table, near the camera
        beyond = image[16:20]         # the floor in the light, beyond the table
        assert under.max() == 0 and beyond.mean() > 0, policy


@pytest.mark.parametrize("policy", ["weight", "paths"])
def test_nan_in_a_texture_is_dropped_and_counted(policy):
    """A reflectance texture with NaN texels: the paths that meet them are
    stopped by the kernels' guards and counted; the image stays finite."""
    scene = mi.load_dict(nan_texture())
    result = timebound.render(scene, spp=4, policy=policy)
    dropped = result.report.dropped
    assert np.isfinite(result.image).all() and result.image.max() > 0
    assert dropped["non-finite throughput"] + dropped["non-finite radiance"] > 0
