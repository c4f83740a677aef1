"""The light sampling study: emitters chosen by measured shares against the
scene's own choice (``light_sampling``), at equal spp and at equal time.

Both converge to the same image; what differs is the noise of a sample and
its cost. Renders without reconstruction, so that the noise of the
estimator is what is compared; each scene's shares are measured once (by
a render without a deadline) before the timed renders.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "scenes"
#: (scene file, from the repository's root, and its parameters): the
#: study's scenes of more than one emitter.
SCENES = (("scenes/two-spheres.xml", {}), ("scenes/env-lit.xml", {}),
          ("scenes/mirror-room.xml", {}),
          (str(SHARED / "spd" / "teapot.nff"), {}), (str(SHARED / "tachyon" / "sc98.dat"), {}))
SPP = (1, 4)
BUDGET = 0.05


def scenes() -> list:
    """The study's scenes whose files are here (the classic ones live
    beside the repository)."""
    return [(name, params) for name, params in SCENES if (ROOT / name).exists()]


def study(rounds: int, reps: int, progress=print, ref_spp: int = 512) -> str:
    import timebound
    from timebound import metrics
    from timebound.reference import load_scene_file, reference

    seeds = max(3, rounds * reps)
    modes = ("scene", "measured")
    lines = [f"Renders without reconstruction (`reconstruct='none'`), {seeds} seeds; median "
             f"relMSE against Mitsuba `path` at {ref_spp} spp, with `light_sampling='scene'` "
             f"(each emitter by its `sampling_weight`, as `path`) and `'measured'` (the "
             f"default), at equal spp (no budget) and at a {BUDGET:g} s budget (warm). "
             f"Shares: the measured shares of the scene's emitters, in its order (none: "
             f"within 10% of the scene's own, which is then kept, or no light sampling).",
             "", "| scene | emitters | shares | spp or budget | scene | measured | "
             "measured / scene | time, measured / scene |", "|---|---|---|---|---|---|---|---|"]
    for name, params in scenes():
        progress(f"lights: {Path(name).name}")
        path = ROOT / name
        scene = load_scene_file(path, params)
        max_depth = timebound.api.scene_options(scene).get("max_depth", -1)
        ref, _ = reference(path, spp=ref_spp, max_depth=max_depth, params=params)
        for mode in modes:
            timebound.warmup(scene, reconstruct="none", light_sampling=mode)
        # (a Python emitter's class name is the base class's)
        kinds = ", ".join(type(e).__name__ if e.class_name() == "Emitter" else e.class_name()
                          for e in scene.emitters())
        shares = timebound.render(scene, spp=1, reconstruct="none").report.light_shares
        shown = "none" if shares is None else "/".join(f"{s:.2f}" for s in shares)
        for cell in (*SPP, BUDGET):
            timed = isinstance(cell, float)
            errors = {mode: [] for mode in modes}
            seconds = {mode: [] for mode in modes}
            for seed in range(seeds):
                for mode in modes:
                    result = timebound.render(scene, budget=cell if timed else None,
                                              spp=4096 if timed else cell, seed=seed,
                                              reconstruct="none", light_sampling=mode)
                    errors[mode].append(metrics.relmse(result.image, ref[..., :3]))
                    seconds[mode].append(result.report.elapsed)
            a, b = (float(np.median(errors[m])) for m in modes)
            time_ratio = ("(equal time)" if timed else
                          f"{np.median(seconds['measured']) / np.median(seconds['scene']):.2f}")
            label = f"{cell:g} s" if timed else f"{cell} spp"
            lines.append(f"| `{Path(name).name}` | {kinds} | {shown} | {label} | {a:.4g} | "
                         f"{b:.4g} | {b / a:.2f} | {time_ratio} |")
    return "\n".join(lines)
