"""The accumulation study: what float rounding does to deferred light.

A deferred shadow ray's light counts as if unoccluded until the ray is
traced. Adding it to a path's radiance at once and subtracting it when the
ray is blocked computes ``(L + c) - c``, which in float32 loses whatever of
``L`` lies below the last bit of ``c``: nothing for lights of similar power,
all of ``L`` beside a light 2^24 times brighter whose every shadow ray is
blocked. The worst case is built here: a closed room lit by a dim lamp
inside, beside a sun outside it. Each scheme traces the same samples (the
same random numbers), one bounce per wave with shadows deferred, and every
path's final radiance is compared with float64 radiance kept apart.
"""

from __future__ import annotations

import time

import numpy as np

#: Sun-to-lamp intensity ratios of the study.
RATIOS = (1e3, 1e6, 1e9, 1e12)
#: (name, subtract blocked light, radiance in float64), compared in the study.
SCHEMES = (("float32, added at once, subtracted if blocked", True, False),
           ("float64, added at once, subtracted if blocked", True, True),
           ("float32, kept apart until traced (the renderer's)", False, False))
#: Image size and samples of the study: enough paths for the waves' time to tell.
RES, SPP = 128, 8


def room_beside_a_sun(ratio: float, res: int = 32) -> dict:
    """A closed diffuse room with a ball and a lamp of intensity 1 inside,
    seen from inside, and a point light ``ratio`` times brighter outside:
    every shadow ray towards the sun is blocked, so the image is the lamp's
    light alone."""
    import mitsuba as mi
    T = mi.ScalarTransform4f
    grey = {"type": "diffuse", "reflectance": {"type": "rgb", "value": 0.8}}
    return {"type": "scene",
            "sensor": {"type": "perspective", "fov": 60,
                       "to_world": T().look_at(origin=[0, 0, 0.8], target=[0, -0.3, 0],
                                               up=[0, 1, 0]),
                       "film": {"type": "hdrfilm", "width": res, "height": res,
                                "pixel_format": "rgb"}},
            "room": {"type": "cube", "flip_normals": True, "bsdf": grey},
            "ball": {"type": "sphere", "center": [0.3, -0.7, -0.3], "radius": 0.3},
            "lamp": {"type": "point", "position": [0, 0.8, 0],
                     "intensity": {"type": "rgb", "value": 1.0}},
            "sun": {"type": "point", "position": [5, 5, 5],
                    "intensity": {"type": "rgb", "value": float(ratio)}}}


def radiance_per_sample(scene, take_back: bool, float64: bool, spp: int = 4,
                        max_depth: int = 8, seed: int = 0):
    """Every camera sample's final radiance (N x 3, float64) with one bounce
    per wave and deferred shadows, and the seconds the waves took."""
    import drjit as dr
    import mitsuba as mi

    from .integrators.wave import CameraSetup, WaveSettings, run_wave, spawn_camera_records

    settings = WaveSettings(max_depth=max_depth, deferred=True, take_back=take_back)
    camera = CameraSetup(scene.sensors()[0], seed)
    width, height = camera.crop_size
    rank = dr.arange(mi.UInt32, width * height * spp)
    rec = spawn_camera_records(scene, camera, rank // spp, rank % spp, rank, settings)
    if float64:
        rec.L = mi.Color3d(rec.L)
    dr.eval(rec)
    dr.sync_thread()
    t0 = time.perf_counter()
    while dr.any(rec.alive):
        rec = run_wave(scene, rec, settings)[0]
        dr.eval(rec)
    dr.sync_thread()
    seconds = time.perf_counter() - t0
    L = np.array(dr.select(rec.valid, rec.L, 0.0), dtype=np.float64).reshape(3, -1).T
    return L, seconds


def study(rounds: int, reps: int, progress=print) -> str:
    """Each scheme against float64 kept apart, per sun-to-lamp ratio: the
    largest relative error of a path's radiance, the share of paths off by
    more than 1e-5, the light the image keeps, and the waves' time."""
    import mitsuba as mi

    lines = [f"Every path of a {RES}x{RES} image at {SPP} spp (max_depth 8, one bounce per wave, "
             "shadows deferred) in a closed room lit by a lamp, beside a sun outside it "
             "whose shadow rays are all blocked; each scheme traces the same samples, "
             "compared per path with float64 radiance kept apart. Time: median of "
             f"{max(3, rounds * reps)} runs of the waves, warm.", "",
             "| sun / lamp | scheme | largest relative error of a path | paths off by > 1e-5 "
             "| image mean / exact | time / kept apart |", "|---|---|---|---|---|---|"]
    for ratio in RATIOS:
        progress(f"accumulation: sun {ratio:g} times the lamp")
        scene = mi.load_dict(room_beside_a_sun(ratio, RES))
        exact = radiance_per_sample(scene, take_back=False, float64=True, spp=SPP)[0]
        lit = exact.max(axis=1) > 0
        # Compiled first; then the schemes alternate, so that a slow spell of
        # the machine hits them alike.
        radiance = {name: radiance_per_sample(scene, take_back, float64, SPP)[0]
                    for name, take_back, float64 in SCHEMES}
        times = {name: [] for name, _, _ in SCHEMES}
        for _ in range(max(3, rounds * reps)):
            for name, take_back, float64 in SCHEMES:
                times[name].append(radiance_per_sample(scene, take_back, float64, SPP)[1])
        base = np.median(times[SCHEMES[-1][0]])
        for name, _, _ in SCHEMES:
            L, seconds = radiance[name], np.median(times[name])
            rel = np.abs(L - exact).max(axis=1)[lit] / exact.max(axis=1)[lit]
            lines.append(f"| {ratio:.0e} | {name} | {rel.max():.2g} | {(rel > 1e-5).mean():.1%} "
                         f"| {L.mean() / exact.mean():.4f} | {seconds / base:.2f} |")
    return "\n".join(lines)
