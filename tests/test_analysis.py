"""Skipping what a scene does not need changes nothing in the image."""

import numpy as np
import pytest

import mitsuba as mi
import timebound

from conftest import compare_means, mirror_glass_scene, per_seed_means, shipped


def test_analysis_describes_the_scene():
    needs = timebound.analyze(shipped("env-lit.xml", res_x=8, res_y=6))
    assert needs.environment and needs.emitters_hittable
    assert needs.emitters == {"environment": 1, "delta-direction": 1}
    assert "smooth" in needs.lobes and needs.lights == 2 and needs.scale > 1
    assert needs.switches() == ["no-transmission"] and "environment: yes" in str(needs)
    cornell = timebound.analyze(shipped("cornell-box.xml", res=8))
    assert cornell.emitters == {"area": 1} and cornell.lobe_kind == "smooth"
    assert cornell.switches() == ["no-mixed-lobes", "no-transmission"]


def _mirrors_only(res=16) -> dict:
    scene = mirror_glass_scene(res)
    scene["floor"]["bsdf"] = {"type": "conductor"}
    return scene


def _with_lamp(scene: dict, bsdf: str = "diffuse") -> dict:
    """The scene with an area light above it (a surface of this BSDF)."""
    scene["lamp"] = {"type": "rectangle", "bsdf": {"type": bsdf},
                     "to_world": mi.ScalarTransform4f().translate([0, 3, 0])
                     .rotate([1, 0, 0], 90).scale(0.8),
                     "emitter": {"type": "area", "radiance": {"type": "rgb", "value": 6}}}
    return scene


#: Scenes, each with the switches it allows (SWITCHES order).
SWITCH_CASES = [
    ("point lights, mixed lobes, glass", lambda: mi.load_dict(mirror_glass_scene()),
     ["no-emitter-hits", "no-light-mis"]),
    ("point lights, delta lobes only", lambda: mi.load_dict(_mirrors_only()),
     ["no-emitter-hits", "no-light-sampling", "no-mixed-lobes"]),
    ("area light, delta lobes only",
     lambda: mi.load_dict(_with_lamp(_mirrors_only(), bsdf="null")),
     ["no-light-sampling", "no-mixed-lobes"]),
    ("area light, smooth lobes only, no transmission", lambda: shipped("cornell-box.xml", res=16),
     ["no-mixed-lobes", "no-transmission"]),
    ("point lights, one diffuse sphere", lambda: shipped("lone-sphere.xml", res=16),
     ["no-emitter-hits", "no-light-mis", "no-mixed-lobes", "no-transmission", "no-occlusion"]),
]


@pytest.mark.parametrize("policy", ["paths", "weight"])
@pytest.mark.parametrize("case,make,switches", SWITCH_CASES, ids=[c[0] for c in SWITCH_CASES])
def test_each_switch_renders_the_same_image(case, make, switches, policy):
    scene = make()
    assert timebound.analyze(scene).switches() == switches
    # spp 1: the background switch (which needs spp > 1) stays out of it.
    fast = timebound.render(scene, spp=1, seed=4, policy=policy)
    slow = timebound.render(scene, spp=1, seed=4, policy=policy, specialize=False)
    assert fast.report.specializations == switches and slow.report.specializations == []
    assert np.abs(fast.image - slow.image).max() <= 1e-5 * max(1.0, float(slow.image.max()))
    assert fast.report.largest_kernel < slow.report.largest_kernel
    if {"no-light-sampling", "no-occlusion"} & set(switches):
        assert fast.report.rays["shadow"] == 0
    else:
        assert fast.report.rays["shadow"] == slow.report.rays["shadow"] > 0


@pytest.mark.parametrize("case,make,switches", SWITCH_CASES, ids=[c[0] for c in SWITCH_CASES])
def test_each_switch_alone_shrinks_the_kernel_and_keeps_the_image(case, make, switches):
    """Every switch takes something out of the wave's kernel (counted in IR
    operations), and the image stays what the general kernel renders."""
    scene = make()
    slow = timebound.render(scene, spp=1, seed=2, specialize=False)
    for switch in switches:
        one = timebound.render(scene, spp=1, seed=2, specialize=[switch])
        assert one.report.specializations == [switch]
        assert one.report.largest_kernel < slow.report.largest_kernel, switch
        assert np.abs(one.image - slow.image).max() <= 1e-5 * max(1.0, float(slow.image.max()))


def test_scenes_that_need_everything_get_no_switch():
    """Mixed lobes, glass, point lights and an area light that can be hit,
    and shapes that shadow each other."""
    scene = mi.load_dict(_with_lamp(mirror_glass_scene(8)))
    assert timebound.analyze(scene).switches() == []
    result = timebound.render(scene, spp=2)
    assert result.report.specializations == []


def test_without_transmission_a_split_render_keeps_no_branch_slot():
    """``split_delta`` only splits where a transmitted child exists: in a
    scene with mirrors but nothing to pass through, the records keep no
    branch slot, and the image converges to the same one."""
    from timebound.integrators.records import SLOT_BYTES
    glass = mi.load_dict(mirror_glass_scene(12))
    assert timebound.render(glass, spp=1, split_delta=True).report.record_bytes > SLOT_BYTES
    scene_dict = mirror_glass_scene(12)
    del scene_dict["glass"]
    scene_dict["floor"]["bsdf"] = {"type": "plastic"}   # delta reflection and diffuse
    scene = mi.load_dict(scene_dict)
    assert "no-transmission" in timebound.analyze(scene).switches()
    fast = timebound.render(scene, spp=1, split_delta=True, policy="weight")
    assert fast.report.record_bytes == SLOT_BYTES and fast.report.split_delta
    assert "no-transmission" in fast.report.specializations
    seeds = range(8)
    ours = per_seed_means(lambda s: timebound.render(scene, spp=16, seed=s, split_delta=True,
                                                     reconstruct="none").image, seeds)
    theirs = per_seed_means(lambda s: timebound.render(
        scene, spp=16, seed=100 + s, split_delta=True, specialize=False,
        reconstruct="none").image, seeds)
    same, figures = compare_means(ours, theirs)
    assert same, figures


def test_specialize_is_a_validated_property():
    scene = mi.cornell_box()
    scene["integrator"] = {"type": "timebound", "specialize": False}
    assert timebound.load(scene).integrator().options.specialize is False
    with pytest.raises(ValueError, match="specialize"):
        timebound.render(shipped("cornell-box.xml", res=8), specialize="yes")
    with pytest.raises(ValueError, match="no-occlusion"):
        timebound.render(shipped("cornell-box.xml", res=8), specialize=["no-ocllusion"])


def test_specialize_names_the_switches_it_allows():
    scene = _ball_in_view()
    scene["integrator"] = {"type": "timebound", "specialize": "no-emitter-hits, no-occlusion"}
    scene = timebound.load(scene)
    assert scene.integrator().options.specialize == ("no-emitter-hits", "no-occlusion")
    every = timebound.render(scene, spp=4, seed=1, specialize=True)
    assert every.report.specializations == ["no-emitter-hits", "no-light-mis", "no-mixed-lobes",
                                            "no-transmission", "no-occlusion",
                                            "one-sample-background"]
    for allowed in (["one-sample-background"], ("no-occlusion", "no-emitter-hits")):
        one = timebound.render(scene, spp=4, seed=1, specialize=allowed)
        assert one.report.specializations == sorted(allowed, key=every.report.specializations.index)
        assert np.abs(one.image - every.image).max() <= 1e-5 * max(1.0, float(every.image.max()))


def _lone(shape: dict, env: bool = False) -> dict:
    from timebound.stress import camera
    scene = {"type": "scene", "sensor": camera(origin=(0, 1, 4), res=16), "shape": shape,
             "key": {"type": "point", "position": [2, 2, 2], "intensity": {"type": "rgb", "value": 8}},
             "fill": {"type": "point", "position": [-2, -1, 1], "intensity": {"type": "rgb", "value": 3}}}
    if env:
        scene["sky"] = {"type": "constant", "radiance": {"type": "rgb", "value": 0.3}}
    return scene


@pytest.mark.parametrize("policy", ["paths", "weight"])
@pytest.mark.parametrize("shape,env", [
    ({"type": "sphere", "bsdf": {"type": "plastic"}}, False),
    ({"type": "cube", "to_world": mi.ScalarTransform4f().translate([0.2, 0, 0]).scale([1, 0.6, 0.8])},
     True),
    ({"type": "rectangle", "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse"}}}, False),
])
def test_a_lone_convex_or_flat_shape_traces_no_shadow_ray(shape, env, policy):
    scene = mi.load_dict(_lone(shape, env))
    assert "no-occlusion" in timebound.analyze(scene).switches()
    fast = timebound.render(scene, spp=8, seed=4, policy=policy)
    slow = timebound.render(scene, spp=8, seed=4, policy=policy, specialize=False)
    assert fast.report.rays["shadow"] == 0 < slow.report.rays["shadow"]
    assert np.abs(fast.image - slow.image).max() <= 1e-5 * max(1.0, float(slow.image.max()))


@pytest.mark.parametrize("shape", [
    {"type": "sphere", "flip_normals": True},
    {"type": "sphere", "bsdf": {"type": "twosided", "bsdf": {"type": "diffuse"}}},
    {"type": "sphere", "bsdf": {"type": "dielectric"}},
    {"type": "sphere", "emitter": {"type": "area"}},
    {"type": "cube", "flip_normals": True},
    {"type": "cylinder"},
])
def test_shapes_that_can_shadow_themselves_keep_their_shadow_rays(shape):
    assert timebound.analyze(mi.load_dict(_lone(shape))).occlusion
    two = _lone({"type": "sphere"})
    two["floor"] = {"type": "rectangle", "to_world": mi.ScalarTransform4f().translate([0, -1, 0])
                    .rotate([1, 0, 0], -90).scale(4)}
    assert timebound.analyze(mi.load_dict(two)).occlusion


@pytest.mark.parametrize("policy", ["paths", "weight"])
def test_cutoff_ends_weak_paths_and_only_darkens(policy):
    """With the same random numbers a path the cutoff ends keeps the light
    it had: every pixel is at most what the full paths give, and the count
    says how many paths were cut."""
    scene = timebound.load(shipped("cornell-box.xml", res=16))
    full = timebound.render(scene, spp=8, seed=2, policy=policy)
    cut = timebound.render(scene, spp=8, seed=2, policy=policy, cutoff=0.2)
    assert full.report.paths_below_cutoff == 0 < cut.report.paths_below_cutoff
    assert cut.report.rays["bounce"] < full.report.rays["bounce"]
    assert (cut.image <= full.image + 1e-5 * full.image.max()).all()
    assert cut.image.mean() < full.image.mean()


@pytest.mark.parametrize("value", [-0.1, 1.0, float("nan"), "0.1", True])
def test_cutoff_is_validated(value):
    with pytest.raises(ValueError, match="cutoff"):
        timebound.render(shipped("cornell-box.xml", res=8), spp=1, cutoff=value)


def _ball_in_view(sky=None, rfilter="gaussian", **sensor) -> dict:
    """A diffuse ball in the middle of a 64x64 view, under a point light."""
    from timebound.stress import camera
    view = camera(origin=(0, 0, 6), res=64, fov=40)
    view.update(sensor)
    view["film"]["rfilter"] = {"type": rfilter}
    scene = {"type": "scene", "sensor": view, "ball": {"type": "sphere", "bsdf": {"type": "diffuse"}},
             "light": {"type": "point", "position": [2, 3, 4], "intensity": {"type": "rgb", "value": 20}}}
    if sky is not None:
        scene["sky"] = sky
    return scene


CONSTANT_SKY = {"type": "constant", "radiance": {"type": "rgb", "value": [0.3, 0.4, 0.5]}}


@pytest.mark.parametrize("policy", ["paths", "weight", "scanline"])
@pytest.mark.parametrize("sky,rfilter", [(None, "gaussian"), (CONSTANT_SKY, "box"),
                                         (CONSTANT_SKY, "gaussian")])
def test_pixels_that_see_only_a_constant_background_take_one_sample(policy, sky, rfilter):
    from timebound.background import single_sample_pixels
    scene = mi.load_dict(_ball_in_view(sky, rfilter))
    single = single_sample_pixels(scene, scene.sensors()[0])
    assert single is not None and 0.2 < single.mean() < 0.8
    fast = timebound.render(scene, spp=8, seed=4, policy=policy)
    slow = timebound.render(scene, spp=8, seed=4, policy=policy, specialize=False)
    assert "one-sample-background" in fast.report.specializations
    assert fast.report.samples_planned == 64 * 64 + 7 * int((~single).sum())
    assert fast.report.completed and fast.report.rays["camera"] == fast.report.samples_planned
    assert np.abs(fast.image - slow.image).max() <= 1e-5 * max(1.0, float(slow.image.max()))
    # What the spared pixels show, with all their samples, is the background.
    background = 0.0 if sky is None else np.array([0.3, 0.4, 0.5], np.float32)
    assert np.abs(slow.image[single] - background).max() <= 1e-6


def test_batched_spheres_keep_the_background_switch():
    """Spheres batched into one ``ellipsoids`` shape are bounded by its box:
    the pixels beyond it still take one sample, and the image is the same."""
    from timebound.background import single_sample_pixels
    from timebound.scenes.spheres import batch_spheres
    scene = _ball_in_view()
    bsdf = mi.load_dict({"type": "diffuse"})
    del scene["ball"]
    for i, x in enumerate((-0.6, 0.6)):
        scene[f"ball{i}"] = {"type": "sphere", "center": [x, 0, 0], "radius": 0.5, "bsdf": bsdf}
    assert batch_spheres(scene) == 2
    scene = mi.load_dict(scene)
    single = single_sample_pixels(scene, scene.sensors()[0])
    assert single is not None and 0.2 < single.mean() < 0.9
    fast = timebound.render(scene, spp=8, seed=4)
    slow = timebound.render(scene, spp=8, seed=4, specialize=False)
    assert "one-sample-background" in fast.report.specializations
    assert np.abs(fast.image - slow.image).max() <= 1e-5 * max(1.0, float(slow.image.max()))


class _OwnOrder(timebound.Policy):
    def camera_sample(self, rank):
        return rank % self._pixels, rank // self._pixels


@pytest.mark.parametrize("case", ["envmap", "thinlens", "inside", "cornell", "own-order"])
def test_the_background_switch_stays_off_where_samples_could_matter(case):
    from timebound.background import single_sample_pixels
    sky = {"type": "envmap", "bitmap": mi.Bitmap(np.ones((4, 8, 3), np.float32))}
    scene = _ball_in_view(sky if case == "envmap" else None)
    if case == "thinlens":
        scene["sensor"].update(type="thinlens", aperture_radius=0.05, focus_distance=6)
    if case == "inside":
        scene["ball"]["radius"] = 7.0
    scene = shipped("cornell-box.xml", res=16) if case == "cornell" else mi.load_dict(scene)
    policy = _OwnOrder() if case == "own-order" else "paths"
    if case != "own-order":
        # (the Cornell box's white walls are one merged mesh, whose bbox()
        # Mitsuba leaves short of its vertices: the bound comes from those)
        assert single_sample_pixels(scene, scene.sensors()[0]) is None
    result = timebound.render(scene, spp=2, policy=policy)
    assert "one-sample-background" not in result.report.specializations
    assert result.report.samples_planned == 2 * result.report.width * result.report.height


@pytest.mark.parametrize("deferred", [True, False])
@pytest.mark.parametrize("switched", [
    {}, {"sample_emitters": False}, {"lobes": "delta"}, {"lobes": "smooth"},
    {"occlusion": False}, {"hit_emitters": False, "light_mis": False, "refraction": False}])
def test_a_wave_returns_records_as_wide_as_its_lanes(deferred, switched):
    """A field a switch passes through keeps one entry per lane: a field one
    entry wide would be written past its end by the pool's next scatter."""
    import drjit as dr
    from timebound.integrators.wave import (CameraSetup, WaveSettings, run_wave,
                                            spawn_camera_records)
    scene = mi.load_dict(mirror_glass_scene(8))
    settings = WaveSettings(deferred=deferred, **switched)
    lanes = 64
    rank = dr.arange(mi.UInt32, lanes)
    rec = spawn_camera_records(scene, CameraSetup(scene.sensors()[0], 0), rank, rank * 0,
                               rank, settings)
    for _ in range(2):
        rec, _, _ = run_wave(scene, rec, settings)
        widths = {name: dr.width(value) for name, value in rec.fields().items()}
        assert set(widths.values()) == {lanes}, widths
