"""The hole-filling study: what filling the untraced pixels does to relMSE.

Renders cut short by tiny budgets (a first pass unfinished) are filled in
three ways from the same traced pixels: left black, plain pull-push, and
the capped pull-push of the ``fill`` method (:func:`timebound.film.pull_push`). Comparing
them on the same renders leaves the timing of the renders out of the
comparison. Beside them: in how many renders the fill ran inside the
budget, and how long it took there.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
SHARED = ROOT.parent / "shared" / "scenes"
#: (scene file, its parameters, budget in seconds): budgets at which the
#: first pass is cut, on the scenes of the error study and a larger Cornell box.
CELLS = (("scenes/cornell-box.xml", {"res": "256"}, 0.015),
         ("scenes/cornell-box.xml", {"res": "256"}, 0.02),
         ("scenes/env-lit.xml", {}, 0.01),
         ("scenes/env-lit.xml", {}, 0.015),
         ("scenes/two-spheres.xml", {}, 0.01),
         ("scenes/two-spheres.xml", {}, 0.015),
         (str(SHARED / "spd" / "teapot.nff"), {}, 0.035),
         (str(SHARED / "spd" / "teapot.nff"), {}, 0.05),
         (str(SHARED / "tachyon" / "sc98.dat"), {}, 0.03),
         (str(SHARED / "tachyon" / "sc98.dat"), {}, 0.05),
         (str(SHARED / "tachyon" / "sc98.dat"), {}, 0.1))


def cells() -> list:
    """The cells whose scene file is here (the classic ones need shared/)."""
    return [cell for cell in CELLS if (ROOT / cell[0]).exists()]


def warm_cell(path: Path, params: dict, ref_spp: int, reconstruct: str):
    """A cell's scene, warmed up for ``reconstruct``, and its reference."""
    import timebound
    from timebound.reference import load_scene_file, reference
    scene = load_scene_file(path, params)
    max_depth = timebound.api.scene_options(scene).get("max_depth", -1)
    ref, _ = reference(path, spp=ref_spp, max_depth=max_depth, params=params)
    timebound.warmup(scene, reconstruct=reconstruct)
    return scene, ref


def study(rounds: int, reps: int, progress=print, ref_spp: int = 512) -> str:
    import timebound
    from timebound import metrics
    from timebound.film import pull_push

    seeds = max(3, rounds * reps)
    lines = [f"Renders under a budget that cuts the first pass (`reconstruct='fill'`, "
             f"after `timebound.warmup`), {seeds} seeds a cell; the holes of each render "
             f"left black, filled by plain pull-push, and by the pull-push that caps (`fill`) "
             f"each traced pixel at the upper quartile of their luminance. Median "
             f"relMSE against Mitsuba `path` at {ref_spp} spp; coverage: the share of "
             f"pixels traced; filled: the renders whose fill ran inside the budget, and "
             f"its median time there.", "",
             "| scene | budget (s) | coverage | black | plain pull-push | capped (`fill`) "
             "| filled | fill (ms) |",
             "|---|---|---|---|---|---|---|---|"]
    for name, params, budget in cells():
        path = ROOT / name
        progress(f"hole filling: {path.name} at {budget:g} s")
        scene, ref = warm_cell(path, params, ref_spp, "fill")
        errors = {"black": [], "plain": [], "capped": []}
        shares, fill_times = [], []
        for seed in range(seeds):
            result = timebound.render(scene, budget=budget, spp=4096, seed=seed,
                                      reconstruct="fill")
            raw = np.ascontiguousarray(result.raw[..., :3])
            weights = result.coverage.astype(np.float32)
            shares.append(result.coverage.mean())
            if result.report.reconstruction == "fill" and not result.coverage.all():
                fill_times.append(result.report.reconstruction_time)
            for method, image in (("black", raw), ("plain", pull_push(raw, weights)),
                                  ("capped", pull_push(raw, weights, capped=True))):
                errors[method].append(metrics.relmse(image, ref))
        label = " ".join([f"`{path.name}`"] + [f"{k}={v}" for k, v in params.items()])
        holes = sum(share < 1 for share in shares)
        fill_ms = f"{1e3 * np.median(fill_times):.1f}" if fill_times else "-"
        lines.append(f"| {label} | {budget:g} | {np.median(shares):.2f} | "
                     + " | ".join(f"{np.median(errors[m]):.4g}" for m in errors)
                     + f" | {len(fill_times)} of {holes} | {fill_ms} |")
    return "\n".join(lines)
