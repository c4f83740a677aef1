"""Emitter sampling by measured shares: the same sampling as the scene's where
the shares are its own, consistent pdfs where they are not, the shares the
measurement must find where they are known, and the noise they save."""

import numpy as np
import pytest

import drjit as dr
import mitsuba as mi
import timebound
from timebound.integrators import lights

from conftest import mirror_glass_scene, shipped


def _mixed_emitters() -> mi.Scene:
    """A point light, a rectangular area light and a constant sky over a
    diffuse floor."""
    scene = mirror_glass_scene(res=8)
    scene.pop("light2")
    scene["panel"] = {"type": "rectangle",
                      "to_world": mi.ScalarTransform4f().translate([0, 3, 0]).rotate([1, 0, 0], 90),
                      "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 4.0}}}
    scene["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": 0.3}}
    return mi.load_dict(scene)


def _floor_points(n: int = 512) -> mi.SurfaceInteraction3f:
    rng = mi.PCG32(n)
    si = dr.zeros(mi.SurfaceInteraction3f, n)
    si.p = mi.Point3f(4 * rng.next_float32() - 2, 0.0, 4 * rng.next_float32() - 2)
    si.n = mi.Normal3f(0, 1, 0)
    si.sh_frame = mi.Frame3f(si.n)
    si.wi = mi.Vector3f(0, 0, 1)
    return si


def _samples(n: int = 512) -> mi.Point2f:
    rng = mi.PCG32(n, 7)
    return mi.Point2f(rng.next_float32(), rng.next_float32())


def test_the_scenes_own_shares_sample_as_the_scene_does():
    scene = _mixed_emitters()
    choice = lights.LightChoice(scene, lights.own_shares(scene))
    si, sample = _floor_points(), _samples()
    theirs, their_weight = scene.sample_emitter_direction(si, sample, False, True)
    ours, our_weight = choice.sample_direction(si, sample, mi.Bool(True))
    # (to float rounding: the scene reuses the sample's first coordinate
    # through its own normalisation of the cdf)
    for a, b in ((our_weight, their_weight), (ours.pdf, theirs.pdf), (ours.p, theirs.p)):
        assert np.allclose(np.array(a), np.array(b), rtol=1e-4, atol=1e-5)
    smooth = ~theirs.delta
    assert dr.any(smooth)
    assert np.allclose(np.array(choice.pdf_direction(si, theirs, smooth)),
                       np.array(scene.pdf_emitter_direction(si, theirs, smooth)), rtol=1e-6)


def test_other_shares_give_the_pdf_they_sample_with():
    """What an emitter hit's MIS weight reads is the pdf of the sample that
    would have reached it: each emitter's share times its direction's."""
    scene = _mixed_emitters()
    shares = np.array([0.6, 0.3, 0.1])
    choice = lights.LightChoice(scene, shares)
    si, sample = _floor_points(4096), _samples(4096)
    ds, _ = choice.sample_direction(si, sample, mi.Bool(True))
    smooth = ~ds.delta & (ds.pdf > 0)
    assert dr.count(smooth) > 100
    pdf = np.array(choice.pdf_direction(si, ds, smooth))[np.array(smooth)]
    assert np.allclose(pdf, np.array(ds.pdf)[np.array(smooth)], rtol=1e-5)
    # Each emitter is chosen as often as its share says (binomial bounds).
    index = np.array(dr.reinterpret_array(mi.UInt32, ds.emitter))
    ids = np.array(dr.reinterpret_array(mi.UInt32, scene.emitters_dr()))
    counts = np.array([(index == i).sum() for i in ids])
    sigma = np.sqrt(4096 * shares * (1 - shares))
    assert np.all(np.abs(counts - 4096 * shares) < 5 * sigma), counts


def test_lights_in_one_place_take_shares_by_their_intensity():
    """Two point lights at one place, one three times the other: at every
    probe the first brings three times the second, so the root of its
    second moment is three times the other's: shares 3:1 before a tenth
    of the scene's own (uniform) choice is mixed back in."""
    scene = mirror_glass_scene(res=8)
    scene.pop("light2")
    scene["light1"]["intensity"]["value"] = 30
    scene["light3"] = {"type": "point", "position": [-2, 4, 3],
                       "intensity": {"type": "rgb", "value": 10}}
    scene = mi.load_dict(scene)
    shares = lights.measured_shares(scene, scene.sensors()[0])
    expected = (1 - lights.DEFENSIVE) * np.array([0.75, 0.25]) + lights.DEFENSIVE * 0.5
    assert np.allclose(shares, expected, rtol=1e-4), shares


def test_a_sun_takes_the_samples_a_sky_would_duplicate():
    """Under a constant sky and a sun, the diffuse BSDF's samples find the
    sky; the emitter samples go to the sun, and the noise of one sample a
    pixel (the variance over seeds) falls."""
    scene = shipped("env-lit.xml", res_x=32, res_y=24)
    sky, sun = (e.class_name() for e in scene.emitters())
    assert (sky, sun) == ("ConstantBackgroundEmitter", "DirectionalEmitter")
    shares = lights.measured_shares(scene, scene.sensors()[0])
    assert shares[1] > shares[0]

    def noise(light_sampling):
        images = np.stack([timebound.render(scene, spp=1, seed=s, reconstruct="none",
                                            light_sampling=light_sampling).image
                           for s in range(8)])
        return images.var(axis=0, ddof=1).mean()
    assert noise("measured") < noise("scene")


def test_renders_under_a_deadline_use_only_shares_already_measured():
    scene = shipped("two-spheres.xml", res_x=32, res_y=24)
    first = timebound.render(scene, budget=10.0, spp=1, reconstruct="none")
    assert first.report.light_shares is None
    measured = timebound.render(scene, spp=1, reconstruct="none").report.light_shares
    assert measured is not None and measured[0] > measured[1]   # the brighter, nearer light
    again = timebound.render(scene, budget=10.0, spp=1, reconstruct="none")
    assert again.report.light_shares == measured
    mitsubas = timebound.render(scene, spp=1, reconstruct="none", light_sampling="scene")
    assert mitsubas.report.light_shares is None


def test_warm_up_measures_the_shares_for_renders_under_a_deadline():
    scene = shipped("two-spheres.xml", res_x=24, res_y=16)
    timebound.warmup(scene, reconstruct="none")
    report = timebound.render(scene, budget=10.0, spp=1, reconstruct="none").report
    assert report.light_shares is not None


def test_a_scene_with_one_emitter_keeps_its_own_choice():
    scene = shipped("cornell-box.xml", res=16)
    assert timebound.render(scene, spp=1).report.light_shares is None


def test_light_sampling_refuses_unknown_values():
    with pytest.raises(ValueError, match="light_sampling: expected one of measured, scene"):
        timebound.RenderOptions(light_sampling="uniform")
