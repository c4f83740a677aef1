"""The instrument measures what it claims: references, metrics, baselines."""

from pathlib import Path

import numpy as np
import pytest

import mitsuba as mi
import timebound
from timebound import baselines, metrics
from timebound.reference import reference

from conftest import SCENES


def plane_under_sky(albedo=0.5, sky=2.0, res=16) -> dict:
    """A diffuse plane filling the view under a constant sky: every pixel's
    radiance is albedo * sky exactly (the plane cannot see itself)."""
    return {
        "type": "scene",
        "integrator": {"type": "path", "max_depth": -1},
        "sensor": {"type": "perspective", "fov": 30,
                   "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 3], target=[0, 0, 0],
                                                               up=[0, 1, 0]),
                   "film": {"type": "hdrfilm", "width": res, "height": res,
                            "pixel_format": "rgb", "rfilter": {"type": "box"}}},
        "sky": {"type": "constant", "radiance": {"type": "rgb", "value": sky}},
        "plane": {"type": "rectangle", "to_world": mi.ScalarTransform4f().scale(10),
                  "bsdf": {"type": "diffuse", "reflectance": {"type": "rgb", "value": albedo}}},
    }


def test_metrics_on_an_analytic_reference():
    """Against the known image, the error is the estimator's noise alone:
    two independent renders a and b differ by twice the variance, so
    relMSE(a, truth) ~ relMSE(a, b) / 2; a bias would add to the first."""
    truth = np.full((16, 16, 3), 0.5 * 2.0, np.float32)
    scene = timebound.load(plane_under_sky())
    a = timebound.render(scene, spp=64, seed=1).image
    b = timebound.render(scene, spp=64, seed=2).image
    noise = metrics.relmse(a, b) / 2
    assert 0 < metrics.relmse(a, truth) < 2.0 * noise
    # The mean over 256 pixels: within 4 standard errors of the truth.
    assert abs(a.mean() - 1.0) < 4 * np.sqrt(2 * noise * 1.01 / a[..., 0].size)
    assert metrics.psnr(a, truth) == pytest.approx(
        10 * np.log10(1.0 / metrics.mse(a, truth)))


def test_a_method_that_does_nothing_scores_worse_than_one_that_renders():
    scene = timebound.load(plane_under_sky())
    truth = np.full((16, 16, 3), 1.0, np.float32)
    nothing = timebound.render(scene, budget=0.0, spp=16).image
    something = timebound.render(scene, spp=4).image
    assert metrics.relmse(nothing, truth) > 10 * metrics.relmse(something, truth)


def test_reference_is_cached_and_keyed_by_settings(tmp_path, monkeypatch):
    monkeypatch.setenv("TIMEBOUND_CACHE", str(tmp_path))
    path = SCENES / "cornell-box.xml"
    a, meta_a = reference(path, spp=4, params={"res": 12})
    b, meta_b = reference(path, spp=4, params={"res": 12})
    assert np.array_equal(a, b) and meta_a["key"] == meta_b["key"]
    assert a.shape == (12, 12, 3) and meta_a["spp"] == 4 and meta_a["noise_relmse"] > 0
    c, meta_c = reference(path, spp=8, params={"res": 12})
    assert meta_c["key"] != meta_a["key"]
    assert len(list(tmp_path.rglob("*.npy"))) == 2


def test_reference_key_follows_the_code_that_reads_the_file(monkeypatch):
    """A reader's mapping makes the scene of an NFF file: the key covers the
    readers' code (and the classic BSDF's) for such files."""
    from timebound import reference as module
    nff, xml = SCENES / "teapot.nff", SCENES / "cornell-box.xml"
    before = module.code_digest(nff), module.code_digest(xml)
    real = Path.read_bytes
    monkeypatch.setattr(Path, "read_bytes", lambda self: real(self) + (
        b"#changed" if self.name == "nff.py" else b""))
    assert module.code_digest(nff) != before[0]
    assert module.code_digest(xml) == before[1]


def test_mitsuba_baselines_respect_the_budget_and_average_passes():
    scene = timebound.load(plane_under_sky())
    planner = baselines.SppPlanner(scene)  # compiles path's kernel for both
    image, elapsed, passes = baselines.mitsuba_progressive(scene, 0.2)
    assert passes >= 2 and elapsed < 0.2 + 0.3
    assert np.abs(image.mean() - 1.0) < 0.05
    image, elapsed, spp = planner(scene, 0.2)
    assert spp >= 1 and np.isfinite(image).all()


def test_the_error_study_counts_its_goals_over_its_cells():
    """Two budgets of one scene: at the short one (within the time of one
    progressive pass, which overran it) auto is below a quarter of
    progressive and below half the best baseline but above `none`, and 5x
    below scanline order, which covered a third of the image; at the long
    one above the best baseline, scanline covering it all. Each count names
    what it counted."""
    from timebound import bench

    budgets = bench.ERROR_BUDGETS[:2]
    relmse = {("auto", budgets[0]): 0.01, ("none", budgets[0]): 0.005,
              ("mitsuba-progressive", budgets[0]): 0.1, ("mitsuba-spp", budgets[0]): 0.05,
              ("auto", budgets[1]): 0.02, ("none", budgets[1]): 0.03,
              ("mitsuba-progressive", budgets[1]): 0.01, ("mitsuba-spp", budgets[1]): 0.015,
              ("scanline", budgets[0]): 0.06, ("scanline", budgets[1]): 0.03}
    took = {budgets[0]: 2.0 * budgets[0], budgets[1]: budgets[1]}
    coverage = {budgets[0]: 0.3, budgets[1]: 1.0}
    rows = [{"scene": "s", "method": method, "budget": budget, "relmse": error,
             "elapsed": took[budget] if method == "mitsuba-progressive" else budget,
             "work": 1 if method == "mitsuba-progressive" else 0,
             "coverage": coverage[budget]}
            for (method, budget), error in relmse.items()]

    def median(scene, method, budget, key):
        return float(np.median([r[key] for r in rows if (r["scene"], r["method"], r["budget"])
                                == (scene, method, budget)]))
    # (later budgets have no rows: only the first two are cells here)
    text = bench._error_goals(rows, median, ["s"], budgets=budgets)[0]
    assert "at or below the best Mitsuba baseline in 1 of 2" in text
    assert "at or below `none` in 1 of 2" in text
    assert "(1 cells), below half the best baseline in 1 and 4x below" in text
    assert "progressive in 1;" in text
    assert "without weight (1 cells), 5x below it in 1." in text
    rows = [dict(r, relmse=0.04) if r["method"] == "scanline" else r for r in rows]
    assert "5x below it in 0." in bench._error_goals(rows, median, ["s"], budgets=budgets)[0]
    assert "in 1 cells" in text and f"`s` at {budgets[0]:g} s" in text
