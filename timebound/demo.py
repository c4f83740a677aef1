"""``make demo``: a shipped scene under a deadline, against Mitsuba's ``path``
at equal time, both measured against a converged ``path`` render."""

from __future__ import annotations

import json
import time
from pathlib import Path

import drjit as dr
import mitsuba as mi
import numpy as np

from . import api, metrics

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def mitsuba_progressive(scene: mi.Scene, budget: float, integrator: mi.Integrator):
    """What a user does without timebound: 1-spp passes with new seeds until
    the next pass would not fit the budget, averaged. Returns (image, passes,
    elapsed)."""
    start = time.perf_counter()
    total, passes, last = None, 0, 0.0
    while True:
        now = time.perf_counter()
        if passes and now - start + last > budget:
            break
        image = mi.render(scene, integrator=integrator, spp=1, seed=passes)
        dr.eval(image)
        dr.sync_thread()
        last = time.perf_counter() - now
        total = np.array(image) if total is None else total + np.array(image)
        passes += 1
    return (total / passes)[..., :3], passes, time.perf_counter() - start


def run_demo(out_dir: Path, budget: float = 0.5, scene_name: str = "two-spheres.xml",
             reference_spp: int = 256) -> int:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = SCENES / scene_name
    scene = api.load(path)
    max_depth = api.scene_options(scene).get("max_depth", -1)
    path_integrator = mi.load_dict({"type": "path", "max_depth": max_depth})

    print(f"scene {path.name}; compiling kernels (not timed) ...")
    api.warmup(scene)
    mitsuba_progressive(scene, 0.0, path_integrator)

    print(f"rendering a reference: Mitsuba path, {reference_spp} spp ...")
    reference = np.array(mi.render(scene, integrator=path_integrator, spp=reference_spp,
                                   seed=12345))[..., :3]

    result = api.render(scene, budget=budget, spp=1024)
    ours = result.image
    theirs, passes, their_time = mitsuba_progressive(scene, budget, path_integrator)

    rows = {
        "timebound": (ours, result.report.elapsed),
        f"mitsuba path, {passes} x 1 spp": (theirs, their_time),
    }
    print(f"\nbudget {budget:.3f} s                    elapsed    relMSE      PSNR")
    summary = {"budget": budget, "scene": path.name, "methods": {}}
    for name, (image, elapsed) in rows.items():
        rel, db = metrics.relmse(image, reference), metrics.psnr(image, reference)
        print(f"  {name:28s} {elapsed:7.3f} s  {rel:9.5f}  {db:6.2f} dB")
        summary["methods"][name] = {"elapsed": elapsed, "relmse": rel, "psnr": db}
    summary["report"] = result.report.to_dict()

    side_by_side = np.concatenate([ours, theirs, reference], axis=1)
    api.save_image(side_by_side, out_dir / "comparison.png")
    api.save_image(ours, out_dir / "timebound.exr")
    (out_dir / "report.json").write_text(json.dumps(summary, indent=2))
    print(f"\n{out_dir / 'comparison.png'}: timebound | Mitsuba path at equal time | "
          f"reference\n{out_dir / 'report.json'}: the render report")
    return 0
