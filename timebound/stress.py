"""Scenes built to break things: many and extreme lights, deep specular
chains, extreme scales, grazing angles, sidedness, degenerate geometry, NaN
in a texture, and the worst case of deferred light (a room beside a sun).

The stress tests render each to completion and check invariants on it;
``timebound bench stress`` renders each and tabulates what the kernels'
guards dropped, the most negative pixel and how far deferred and immediate
shadows differ. Each builder returns a Mitsuba scene dict; ``CASES`` maps a
case's name to (builder, max_depth).
"""

from __future__ import annotations

import mitsuba as mi
import numpy as np

from .accumulation import room_beside_a_sun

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


def nan_texture():
    """A floor whose reflectance texture has NaN texels, under a constant sky."""
    texels = np.full((8, 8, 3), 0.5, np.float32)
    texels[::2, ::2] = np.nan
    return {"type": "scene", "sensor": camera(), "light": {"type": "constant"},
            "floor": floor(bsdf={"type": "diffuse", "reflectance": {
                "type": "bitmap", "bitmap": mi.Bitmap(texels), "filter_type": "nearest",
                "raw": True}})}


def table_lit_from_above():
    """A table top between a point light and the floor, seen from the side
    (32x32): the floor under it must stay exactly dark."""
    return {"type": "scene", "sensor": camera(origin=(0, 0.3, 3), target=(0, 0.3, 0), res=32),
            "floor": floor(),
            "top": {"type": "rectangle", "to_world": T().translate([0, 1, 0])
                    .rotate([1, 0, 0], 90).scale(1.5), "bsdf": {"type": "diffuse"}},
            "light": {"type": "point", "position": [0, 3, 0],
                      "intensity": {"type": "rgb", "value": 30}}}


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
    "NaN in a reflectance texture": (nan_texture, -1),
}


def render_both_shadow_modes(scene, policy: str, max_depth: int) -> dict:
    """A case rendered to completion (4 spp, seed 11) with deferred and with
    immediate shadows, the same random numbers in both: shadow mode ->
    :class:`timebound.Result`."""
    import timebound
    return {shadows: timebound.render(scene, spp=4, seed=11, policy=policy, shadows=shadows,
                                      max_depth=max_depth, pool_capacity=1 << 14)
            for shadows in ("deferred", "immediate")}


def study(rounds: int, reps: int, progress=print) -> str:
    """Render every case to completion (16x16, 4 spp, both policies and
    shadow modes) and tabulate what the guards dropped, the most negative
    pixel and the largest per-pixel difference of deferred and immediate."""
    lines = ["Each case rendered to completion at 16x16, 4 spp, seed 11, with the `weight` "
             "(one bounce per wave) and `paths` policies, deferred and immediate shadows; "
             "rays and dropped paths summed over the four renders.", "",
             "| case | rays traced | dropped: non-finite throughput | non-finite radiance "
             "| most negative pixel / brightest | deferred vs immediate, largest relative "
             "difference of a pixel |", "|---|---|---|---|---|---|"]
    for case, (make, max_depth) in CASES.items():
        progress(f"stress: {case}")
        scene = mi.load_dict(make())
        rays = broken = spoiled = 0
        lowest, worst = 0.0, 0.0
        for policy in ("weight", "paths"):
            images = {}
            for shadows, result in render_both_shadow_modes(scene, policy, max_depth).items():
                report = result.report
                rays += sum(report.rays.values())
                broken += report.dropped["non-finite throughput"]
                spoiled += report.dropped["non-finite radiance"]
                image = np.asarray(result.tensor, np.float64)
                lowest = min(lowest, image.min() / max(np.abs(image).max(), 1e-30))
                images[shadows] = image
            gap = np.abs(images["deferred"] - images["immediate"])
            lit = images["immediate"] != 0
            worst = max(worst, float((gap[lit] / np.abs(images["immediate"][lit])).max(initial=0)),
                        float(gap[~lit].max(initial=0)))
        lines.append(f"| {case} | {rays} | {broken} | {spoiled} | {lowest:.2g} | {worst:.2g} |")
    return "\n".join(lines)
