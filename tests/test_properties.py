"""Properties of the scheduler and the pool, over any wave sizes, pool sizes,
policies, shadow modes and budgets (Hypothesis, derandomised: the same
examples on every run).

* With unlimited time the image does not depend on how the work was cut
  into waves or ordered: every record's random numbers depend only on its
  pixel, its sample index and the seed, so only the order of float sums
  differs (``adaptive`` excepted: it still traces every planned sample).
* Under any budget the result is a valid image and an honest report.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import timebound
from conftest import shipped

SCENE = shipped("two-spheres.xml", res_x=12, res_y=9)
PIXELS = 12 * 9
SPP = 4
PROPERTY = settings(derandomize=True, max_examples=25, deadline=None,
                    suppress_health_check=[HealthCheck.too_slow])

#: ``adaptive`` decides its samples from what the waves before have seen,
#: so how the work is cut changes its image (tests/test_convergence.py
#: checks what it converges to).
EVEN_POLICIES = sorted(set(timebound.BUILTIN_POLICIES) - {"adaptive"})


def ways_to_cut_the_work(policies=tuple(sorted(timebound.BUILTIN_POLICIES))):
    return st.fixed_dictionaries({
        "policy": st.sampled_from(policies),
        "shadows": st.sampled_from(["deferred", "immediate"]),
        "wave_size": st.one_of(st.none(), st.integers(1, 3 * PIXELS * SPP)),
        "pool_capacity": st.integers(1, 2 * PIXELS * SPP),
    })


@pytest.fixture(scope="module")
def reference():
    image = timebound.render(SCENE, spp=SPP, seed=5, policy="weight",
                             reconstruct="none").image
    assert image.max() > 0
    return image


@PROPERTY
@given(options=ways_to_cut_the_work(EVEN_POLICIES))
def test_unlimited_time_gives_one_image_however_the_work_is_cut(reference, options):
    result = timebound.render(SCENE, spp=SPP, seed=5, reconstruct="none", **options)
    report = result.report
    assert report.completed and report.samples_traced == PIXELS * SPP
    assert report.paths_in_flight == 0 and report.shadows_pending == 0
    np.testing.assert_allclose(result.image, reference, rtol=0, atol=1e-5 * reference.max())


@PROPERTY
@given(options=ways_to_cut_the_work(["adaptive"]))
def test_adaptive_traces_every_planned_sample_however_the_work_is_cut(options):
    result = timebound.render(SCENE, spp=9, seed=5, reconstruct="none", **options)
    report = result.report
    assert report.completed and report.samples_traced == PIXELS * 9
    assert report.paths_in_flight == 0 and report.shadows_pending == 0
    assert result.image.max() > 0 and np.isfinite(result.image).all()


@PROPERTY
@given(options=ways_to_cut_the_work(),
       budget=st.one_of(st.just(0.0), st.floats(1e-4, 0.05)),
       reconstruct=st.sampled_from(["none", "fill", "auto"]))
def test_any_budget_gives_a_valid_image_and_an_honest_report(options, budget, reconstruct):
    result = timebound.render(SCENE, budget=budget, spp=64, seed=1, reconstruct=reconstruct,
                              **options)
    image, report = result.image, result.report
    assert image.shape == (9, 12, 3) and np.isfinite(image).all()
    assert image.min() >= -1e-6 * max(1.0, float(image.max()))
    assert 0 <= report.samples_traced <= report.samples_planned == PIXELS * 64
    assert report.rays["camera"] == report.samples_traced
    assert math.isclose(report.pixel_coverage, float(result.coverage.mean()), abs_tol=1e-9)
    # What was traced is the raw image: nothing where no sample landed.
    assert not result.raw[..., :3][~result.coverage].any()
    if reconstruct == "none":
        np.testing.assert_array_equal(image, result.raw[..., :3])
