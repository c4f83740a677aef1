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
from timebound.accumulation import radiance_per_sample, room_beside_a_sun

T = mi.ScalarTransform4f


def camera(origin=(0, 1, 5), target=(0, 0, 0), res=16, fov=40, near=1e-3, far=1e4):
    return {"type": "perspective", "fov": fov, "near_clip": near, "far_clip": far,
            "to_world": T().look_at(origin=list(origin), target=list(target), up=[0, 1, 0]),
            "film": {"type": "hdrfilm", "width": res, "height": res, "pixel_format": "rgb"}}


def floor(scale=5.0, y=0.0, bsdf=None):
    return {"type": "rectangle", "to_world": T().translate([0, y, 0]).rotate([1, 0, 0], -90)
            .scale(scale), "bsdf": bsdf or {"type": "diffuse"}}


def many_lights(n=1000):
    rng = np.random.default_rng(0)
    scene = {"type": "scene", "sensor": camera(), "floor": floor(),
             "ball": {"type": "sphere", "center": [0, 0.5, 0], "radius": 0.5}}
    for i, p in enumerate(rng.uniform([-3, 1, -3], [3, 4, 3], size=(n, 3))):
        scene[f"light{i}"] = {"type": "point", "position": p.tolist(),
                              "intensity": {"type": "rgb", "value": 10.0 / n}}
    return scene


def bright_and_dim():
    scene = {"type": "scene", "sensor": camera(), "floor": floor(),
             "ball": {"type": "sphere", "center": [0, 0.5, 0], "radius": 0.5},
             "sun": {"type": "point", "position": [2, 3, 2], "intensity": {"type": "rgb", "value": 1e6}},
             "faint": {"type": "point", "position": [-2, 3, 2], "intensity": {"type": "rgb", "value": 1e-6}}}
    return scene


def facing_mirrors():
    mirror = {"type": "conductor"}
    return {"type": "scene", "sensor": camera(origin=(0, 0.5, 0.9), target=(0, 0.5, -1)),
            "front": {"type": "rectangle", "to_world": T().translate([0, 0.5, -1]).scale(2),
                      "bsdf": mirror},
            "back": {"type": "rectangle", "to_world": T().translate([0, 0.5, 1]).rotate([0, 1, 0], 180)
                     .scale(2), "bsdf": mirror},
            "ball": {"type": "sphere", "center": [0.3, 0.5, 0], "radius": 0.2},
            "light": {"type": "point", "position": [0, 1.5, 0], "intensity": {"type": "rgb", "value": 5}}}


def nested_glass():
    glass = {"type": "dielectric", "int_ior": 1.5}
    return {"type": "scene", "sensor": camera(), "floor": floor(),
            "outer": {"type": "sphere", "center": [0, 0.8, 0], "radius": 0.8, "bsdf": glass},
            "inner": {"type": "sphere", "center": [0, 0.8, 0], "radius": 0.4,
                      "bsdf": {"type": "dielectric", "int_ior": 1.0, "ext_ior": 1.5}},
            "light": {"type": "point", "position": [1, 4, 2], "intensity": {"type": "rgb", "value": 30}}}


def scaled(scale):
    """The same small scene at another scale, light intensity scaled with it."""
    s = scale
    return {"type": "scene", "sensor": camera(origin=(0, s, 5 * s), near=1e-3 * s, far=1e3 * s),
            "floor": floor(5 * s),
            "ball": {"type": "sphere", "center": [0, 0.5 * s, 0], "radius": 0.5 * s},
            "light": {"type": "point", "position": [1 * s, 3 * s, 2 * s],
                      "intensity": {"type": "rgb", "value": 20 * s * s}}}


def tiny_occluder_on_huge_floor():
    return {"type": "scene", "sensor": camera(origin=(0, 0.05, 0.3), target=(0, 0, 0)),
            "floor": floor(1e4),
            "pebble": {"type": "sphere", "center": [0, 0.005, 0], "radius": 0.005},
            "light": {"type": "point", "position": [0, 1, 0], "intensity": {"type": "rgb", "value": 3}}}


def resting_and_coplanar():
    return {"type": "scene", "sensor": camera(),
            "floor": floor(), "twin": floor(bsdf={"type": "diffuse",
                                                  "reflectance": {"type": "rgb", "value": 0.2}}),
            "cube": {"type": "cube", "to_world": T().translate([0, 0.5, 0]).scale(0.5)},
            "light": {"type": "point", "position": [1, 3, 2], "intensity": {"type": "rgb", "value": 20}}}


def degenerate_geometry():
    mesh = mi.Mesh("degenerate", 6, 2)
    params = mi.traverse(mesh)
    params["vertex_positions"] = mi.Float([0, 0, 0, 1, 0, 0, 2, 0, 0,     # collinear: zero area
                                           0, 1, 0, 0, 1, 0, 0, 1, 0])   # one point: zero area
    params["faces"] = mi.UInt32([0, 1, 2, 3, 4, 5])
    params.update()
    return {"type": "scene", "sensor": camera(), "floor": floor(), "flat": mesh,
            "dot": {"type": "sphere", "center": [0, 1, 0], "radius": 0.0},
            "light": {"type": "point", "position": [1, 3, 2], "intensity": {"type": "rgb", "value": 20}}}


def grazing():
    """Light and view skimming a floor: cosines near zero on both sides."""
    return {"type": "scene", "sensor": camera(origin=(0, 0.02, 6), target=(0, 0, -6)),
            "floor": floor(20.0),
            "ball": {"type": "sphere", "center": [0, 0.3, 0], "radius": 0.3},
            "light": {"type": "point", "position": [-30, 0.05, 0],
                      "intensity": {"type": "rgb", "value": 5e3}}}


def sidedness():
    """One-sided, two-sided and flipped polygons, seen from both sides, and
    the classic BSDF (two-sided, glass)."""
    def panel(x, yaw, bsdf, flip=False):
        return {"type": "rectangle", "flip_normals": flip,
                "to_world": T().translate([x, 0.6, 0]).rotate([0, 1, 0], yaw).scale(0.4),
                "bsdf": bsdf}
    # Distinct reflectances: Mitsuba would merge the panels into one mesh,
    # which it cannot do with a flipped one.
    def grey(value):
        return {"type": "diffuse", "reflectance": {"type": "rgb", "value": value}}
    return {"type": "scene", "sensor": camera(origin=(0, 1, 4)), "floor": floor(),
            "front": panel(-1.2, 0, grey(0.5)),
            "back": panel(-0.4, 180, grey(0.6)),
            "flipped": panel(0.4, 0, grey(0.7), flip=True),
            "two-sided": panel(1.2, 180, {"type": "twosided", "bsdf": grey(0.8)}),
            "classic glass": {"type": "sphere", "center": [0, 1.4, 0], "radius": 0.3,
                              "bsdf": {"type": "classic", "diffuse_reflectance": 0.2,
                                       "highlight_reflectance": 0.2, "exponent": 8.0,
                                       "specular_reflectance": 0.2,
                                       "specular_transmittance": 0.4, "ior": 1.5}},
            "light": {"type": "point", "position": [0, 3, -2], "intensity": {"type": "rgb", "value": 20}}}


def camera_on_a_surface():
    """The eye 1e-4 above a floor, looking along it."""
    return {"type": "scene", "sensor": camera(origin=(0, 1e-4, 2), target=(0, 1e-4, -2),
                                              near=1e-5),
            "floor": floor(), "ball": {"type": "sphere", "center": [0, 0.2, 0], "radius": 0.2},
            "light": {"type": "point", "position": [1, 2, 2], "intensity": {"type": "rgb", "value": 10}}}


CASES = {
    "1000 point lights": (many_lights, -1),
    "a light 1e12 times another": (bright_and_dim, -1),
    "facing mirrors, depth 64": (facing_mirrors, 64),
    "facing mirrors, depth 256": (facing_mirrors, 256),
    "nested glass": (nested_glass, 64),
    "scene of size 1e-4": (lambda: scaled(1e-4), -1),
    "scene of size 1e5": (lambda: scaled(1e5), -1),
    "tiny occluder on a huge floor": (tiny_occluder_on_huge_floor, -1),
    "resting cube, coplanar floors": (resting_and_coplanar, -1),
    "zero-area triangles, zero-radius sphere": (degenerate_geometry, -1),
    "grazing light and view": (grazing, -1),
    "one-sided, two-sided and flipped polygons, classic glass": (sidedness, 32),
    "camera 1e-4 above a surface": (camera_on_a_surface, -1),
    "a room beside a sun 1e12 times its lamp": (lambda: room_beside_a_sun(1e12, res=16), -1),
}


@pytest.mark.parametrize("policy", ["weight", "paths"])
@pytest.mark.parametrize("case", CASES)
def test_invariants(case, policy):
    make, max_depth = CASES[case]
    scene = mi.load_dict(make())
    images = {}
    for shadows in ("deferred", "immediate"):
        result = timebound.render(scene, spp=4, seed=11, policy=policy, shadows=shadows,
                                  max_depth=max_depth, pool_capacity=1 << 14)
        image = np.asarray(result.tensor)
        assert np.isfinite(image).all(), (case, shadows)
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


@pytest.mark.parametrize("case", ["grazing light and view",
                                  "one-sided, two-sided and flipped polygons, classic glass",
                                  "camera 1e-4 above a surface"])
def test_converges_to_path(case):
    from conftest import compare_means, per_seed_means
    make, max_depth = CASES[case]
    scene = mi.load_dict(make())
    path = mi.load_dict({"type": "path", "max_depth": max_depth})
    ours = per_seed_means(lambda s: timebound.render(scene, spp=16, seed=s,
                                                     max_depth=max_depth).image, range(8))
    theirs = per_seed_means(lambda s: mi.render(scene, integrator=path, spp=16, seed=100 + s),
                            range(8))
    same, figures = compare_means(ours, theirs)
    assert same, (case, figures)


def test_an_occluded_region_is_dark():
    """Under a table lit from above, no light leaks through the top."""
    scene = mi.load_dict({
        "type": "scene", "sensor": camera(origin=(0, 0.3, 3), target=(0, 0.3, 0), res=32),
        "floor": floor(),
        "top": {"type": "rectangle", "to_world": T().translate([0, 1, 0]).rotate([1, 0, 0], 90)
                .scale(1.5), "bsdf": {"type": "diffuse"}},
        "light": {"type": "point", "position": [0, 3, 0], "intensity": {"type": "rgb", "value": 30}},
    })
    for policy in ("weight", "paths"):
        image = timebound.render(scene, spp=16, seed=2, policy=policy, max_depth=2).image
        under = image[24:, 8:24]      # the floor under the table, near the camera
        beyond = image[16:20]         # the floor in the light, beyond the table
        assert under.max() == 0 and beyond.mean() > 0, policy


@pytest.mark.parametrize("policy", ["weight", "paths"])
def test_nan_in_a_texture_is_dropped_and_counted(policy):
    """A reflectance texture with NaN texels: the paths that meet them are
    stopped by the kernels' guards and counted; the image stays finite."""
    texels = np.full((8, 8, 3), 0.5, np.float32)
    texels[::2, ::2] = np.nan
    scene = mi.load_dict({
        "type": "scene", "sensor": camera(), "light": {"type": "constant"},
        "floor": floor(bsdf={"type": "diffuse", "reflectance": {
            "type": "bitmap", "bitmap": mi.Bitmap(texels), "filter_type": "nearest",
            "raw": True}})})
    result = timebound.render(scene, spp=4, policy=policy)
    dropped = result.report.dropped
    assert np.isfinite(result.image).all() and result.image.max() > 0
    assert dropped["non-finite throughput"] + dropped["non-finite radiance"] > 0
