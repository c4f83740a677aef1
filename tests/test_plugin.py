"""The integrator as Mitsuba sees it: dicts, XML, mi.render, properties."""

import math

import numpy as np
import pytest

import mitsuba as mi
import timebound

from conftest import SCENES, shipped


def cornell(integrator: dict, res: int = 16) -> dict:
    scene = mi.cornell_box()
    scene["sensor"]["film"]["width"] = scene["sensor"]["film"]["height"] = res
    scene["integrator"] = integrator
    return scene


def test_load_dict_and_mi_render_with_a_budget():
    scene = mi.load_dict(cornell({"type": "timebound", "budget": 5.0, "max_depth": 8}))
    image = mi.render(scene, spp=4)
    assert tuple(image.shape) == (16, 16, 3)
    assert np.isfinite(np.array(image)).all() and np.array(image).mean() > 0
    report = scene.integrator().last_report
    assert report.budget == 5.0 and report.spp == 4
    assert report.completed and report.samples_traced == 16 * 16 * 4


def test_xml_integrator_properties():
    xml = """<scene version="3.0.0">
      <integrator type="timebound">
        <float name="budget" value="0.5"/>
        <integer name="max_depth" value="3"/>
        <string name="shadows" value="immediate"/>
        <string name="policy" value="scanline"/>
        <integer name="pool_capacity" value="2048"/>
      </integrator>
    </scene>"""
    scene = mi.load_string(xml)
    options = scene.integrator().options
    assert (options.budget, options.max_depth, options.shadows, options.policy,
            options.pool_capacity) == (0.5, 3, "immediate", "scanline", 2048)


@pytest.mark.parametrize("name", ["two-spheres.xml", "two-spheres-glass.xml",
                                  "cornell-box.xml", "env-lit.xml"])
def test_shipped_scenes_render(name):
    params = {"res": 16} if name == "cornell-box.xml" else {"res_x": 16, "res_y": 12}
    scene = shipped(name, spp=2, **params)
    assert isinstance(scene.integrator(), timebound.integrators.TimeboundIntegrator)
    image = mi.render(scene)
    array = np.array(image)
    assert np.isfinite(array).all() and array[..., :3].mean() > 0


@pytest.mark.parametrize("prop,value,needle", [
    ("budget", -1.0, "budget"), ("budget", math.nan, "budget"), ("budget", "soon", "budget"),
    ("policy", "fastest", "scanline"), ("shadows", "never", "deferred, immediate"),
    ("max_depth", -2, "max_depth"), ("pool_capacity", 0, "pool_capacity"),
    ("splats", "atomic", "auto, expanded, local"),
])
def test_bad_properties_name_the_property(prop, value, needle):
    with pytest.raises(ValueError, match=needle) as info:
        timebound.load(cornell({"type": "timebound", prop: value}))
    assert prop in str(info.value)


def test_unknown_property_is_refused():
    with pytest.raises(RuntimeError, match="bogus"):
        timebound.load(cornell({"type": "timebound", "bogus": 1}))


def test_render_result_fields():
    result = timebound.render(cornell({"type": "path", "max_depth": 5}), spp=2, seed=1)
    assert result.image.shape == (16, 16, 3) and result.image.dtype == np.float32
    assert isinstance(result.tensor, mi.TensorXf)
    r = result.report
    assert r.completed and not r.interrupted and r.budget is None
    assert r.rays["camera"] == 16 * 16 * 2 and r.rays["bounce"] > 0 and r.rays["shadow"] > 0
    assert r.waves == len(r.wave_sizes) >= 1
    assert r.paths_in_flight == 0 and r.shadows_pending == 0
    assert "completed" in r.summary()


def test_render_takes_the_scene_integrators_settings():
    """A path integrator's max_depth carries over, so both render the same."""
    result = timebound.render(cornell({"type": "path", "max_depth": 1}), spp=1)
    # Depth 1 is directly visible emission only: no light sampling, no bounce.
    assert result.report.rays["bounce"] == 0 and result.report.rays["shadow"] == 0
    assert result.report.rays["camera"] == 16 * 16


def test_render_accepts_a_file_path():
    result = timebound.render(SCENES / "cornell-box.xml", spp=1)
    assert result.image.shape == (256, 256, 3)


def test_render_refuses_unknown_options_and_bad_scenes():
    with pytest.raises(TypeError, match="bogus"):
        timebound.render(cornell({"type": "path"}), bogus=1)
    with pytest.raises(TypeError, match="mi.Scene"):
        timebound.render(42)
    with pytest.raises(FileNotFoundError):
        timebound.render("no-such-scene.xml")
    with pytest.raises(ValueError, match="spp"):
        timebound.render(cornell({"type": "path"}), spp=0)


def test_rgba_film_keeps_alpha():
    result = timebound.render(shipped("env-lit.xml", res_x=16, res_y=12, spp=2), spp=2)
    assert tuple(result.tensor.shape) == (12, 16, 4)
    alpha = np.array(result.tensor)[..., 3]
    assert np.all((alpha >= 0) & (alpha <= 1 + 1e-6))


def _camera_scene(**objects) -> dict:
    scene = {"type": "scene", "sensor": {
        "type": "perspective",
        "to_world": mi.ScalarTransform4f().look_at(origin=[0, 0, 5], target=[0, 0, 0], up=[0, 1, 0]),
        "film": {"type": "hdrfilm", "width": 8, "height": 8}}}
    scene.update(objects)
    return scene


@pytest.mark.parametrize("policy", ["paths", "weight"])
@pytest.mark.parametrize("objects,lit", [
    ({}, False),                                                   # nothing at all
    ({"ball": {"type": "sphere"}}, False),                         # no emitter
    ({"lamp": {"type": "point", "position": [0, 0, 3]}}, False),   # nothing to light
    ({"sky": {"type": "constant"}}, True),                         # only the sky
])
def test_degenerate_scenes_render_what_they_hold(policy, objects, lit):
    result = timebound.render(_camera_scene(**objects), spp=2, policy=policy)
    assert result.report.completed and np.isfinite(result.image).all()
    assert (result.image.max() > 0) == lit


def test_an_spp_beyond_32_bit_sample_numbers_is_refused():
    with pytest.raises(ValueError, match="spp: at most"):
        timebound.render(_camera_scene(), spp=10 ** 9)
