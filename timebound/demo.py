"""``make demo``: a shipped scene under a deadline, against Mitsuba's ``path``
at equal time, both measured against a converged ``path`` render."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from . import api, metrics
from .baselines import mitsuba_progressive
from .reference import reference

SCENES = Path(__file__).resolve().parents[1] / "scenes"


def run_demo(out_dir: Path, budget: float = 0.5, scene_name: str = "two-spheres.xml",
             reference_spp: int = 256) -> int:
    out_dir.mkdir(parents=True, exist_ok=True)
    path = SCENES / scene_name
    scene = api.load(path)
    max_depth = api.scene_options(scene).get("max_depth", -1)

    print(f"scene {path.name}; compiling kernels (not timed) ...")
    api.warmup(scene)
    # One pass compiles path's kernel (a budget of 0 renders none, and the
    # compile, 0.26 s, fell inside the timed run's first pass).
    mitsuba_progressive(scene, 1e-9, max_depth)

    print(f"reference: Mitsuba path, {reference_spp} spp (cached after the first run) ...")
    converged, _ = reference(path, spp=reference_spp, max_depth=max_depth)

    result = api.render(scene, budget=budget, spp=1024)
    ours = result.image
    theirs, their_time, passes = mitsuba_progressive(scene, budget, max_depth)

    rows = {
        "timebound": (ours, result.report.elapsed),
        f"mitsuba path, {passes} x 1 spp": (theirs, their_time),
    }
    print(f"\nbudget {budget:.3f} s                    elapsed    relMSE      PSNR")
    summary = {"budget": budget, "scene": path.name, "methods": {}}
    for name, (image, elapsed) in rows.items():
        rel, db = metrics.relmse(image, converged), metrics.psnr(image, converged)
        print(f"  {name:28s} {elapsed:7.3f} s  {rel:9.5f}  {db:6.2f} dB")
        summary["methods"][name] = {"elapsed": elapsed, "relmse": rel, "psnr": db}
    summary["report"] = result.report.to_dict()

    side_by_side = np.concatenate([ours, theirs, converged], axis=1)
    api.save_image(side_by_side, out_dir / "comparison.png")
    api.save_image(ours, out_dir / "timebound.exr")
    (out_dir / "report.json").write_text(json.dumps(summary, indent=2))
    print(f"\n{out_dir / 'comparison.png'}: timebound | Mitsuba path at equal time | "
          f"reference\n{out_dir / 'report.json'}: the render report")
    return 0
