"""Renders under a budget return a valid image, on time, and say what they did.
(Tight overshoot figures belong to the benchmark; the bounds here are loose.)"""

import math

import numpy as np
import pytest

import timebound

from conftest import shipped


@pytest.fixture(scope="module")
def scene():
    s = shipped("two-spheres.xml", res_x=64, res_y=48)
    timebound.warmup(s, pool_capacity=1 << 16)
    return s


@pytest.mark.parametrize("budget", [0.0, 0.01, 0.05])
def test_small_budget_returns_a_valid_image_on_time(scene, budget):
    result = timebound.render(scene, budget=budget, spp=256, pool_capacity=1 << 16)
    r = result.report
    assert result.image.shape == (48, 64, 3) and np.isfinite(result.image).all()
    assert r.elapsed < budget + 0.5
    assert not r.completed and r.samples_traced < r.samples_planned
    assert r.shadows_pending == 0  # deferred shadows are settled before develop


def test_budget_zero_traces_nothing(scene):
    result = timebound.render(scene, budget=0.0, spp=4, pool_capacity=1 << 16)
    assert result.report.samples_traced == 0 and result.report.waves == 0
    assert np.all(result.image == 0)


def test_infinite_budget_completes(scene):
    result = timebound.render(scene, budget=math.inf, spp=1, pool_capacity=1 << 16)
    assert result.report.completed and result.report.overshoot == 0


def test_longer_budget_traces_more(scene):
    short = timebound.render(scene, budget=0.05, spp=512, pool_capacity=1 << 16).report
    long = timebound.render(scene, budget=0.4, spp=512, pool_capacity=1 << 16).report
    assert long.samples_traced > short.samples_traced
    assert long.rays_total > short.rays_total
