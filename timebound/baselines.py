"""What a user does without timebound, behind one interface with the
policies so that the benchmark treats every method alike: a method takes a
scene and a budget and returns (image, elapsed seconds, rays or samples)."""

from __future__ import annotations

import time

import drjit as dr
import mitsuba as mi
import numpy as np


def _path(max_depth: int) -> mi.Integrator:
    return mi.load_dict({"type": "path", "max_depth": max_depth})


def mitsuba_progressive(scene: mi.Scene, budget: float, max_depth: int = -1, seed: int = 0):
    """1-spp passes of Mitsuba's ``path`` with new seeds until the next pass
    (predicted from the last) would not fit the budget, averaged."""
    integrator = _path(max_depth)
    start = time.perf_counter()
    total, passes, last = None, 0, 0.0
    while True:
        now = time.perf_counter()
        if now - start + last > budget and (passes or budget <= 0):
            break
        image = mi.render(scene, integrator=integrator, spp=1, seed=seed * 100003 + passes)
        dr.eval(image)
        dr.sync_thread()
        last = time.perf_counter() - now
        total = np.array(image) if total is None else total + np.array(image)
        passes += 1
    if total is None:
        film = scene.sensors()[0].film()
        h, w = int(film.crop_size()[1]), int(film.crop_size()[0])
        return np.zeros((h, w, 3), np.float32), time.perf_counter() - start, 0
    return (total / passes)[..., :3].astype(np.float32), time.perf_counter() - start, passes


class SppPlanner:
    """The largest spp that fits a budget, from a measured rate of samples
    per second (measured once per scene, outside any budget): the time of a
    1-spp render, which also pays each render's fixed part. A render of more
    samples in one call costs less a sample, but not in proportion: chosen
    from the rate of a 4-spp render, 25 spp of ``two-spheres.xml`` overran
    a 0.25 s budget by 20-35%."""

    def __init__(self, scene: mi.Scene, max_depth: int = -1):
        self.integrator = _path(max_depth)
        # The first render compiles (its kernel holds the sample count):
        # timed, it made a pass of two-spheres.xml take 64 ms where
        # later ones took 13-15, and the baseline returned black images at 50 ms.
        mi.render(scene, integrator=self.integrator, spp=1)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            dr.eval(mi.render(scene, integrator=self.integrator, spp=1))
            dr.sync_thread()
            times.append(time.perf_counter() - t0)
        self.seconds_per_spp = sorted(times)[1]

    def __call__(self, scene: mi.Scene, budget: float, seed: int = 0):
        start = time.perf_counter()
        spp = int(budget / self.seconds_per_spp)
        if spp < 1:
            film = scene.sensors()[0].film()
            h, w = int(film.crop_size()[1]), int(film.crop_size()[0])
            return np.zeros((h, w, 3), np.float32), time.perf_counter() - start, 0
        image = mi.render(scene, integrator=self.integrator, spp=spp, seed=seed)
        dr.eval(image)
        dr.sync_thread()
        return np.array(image)[..., :3].astype(np.float32), time.perf_counter() - start, spp
