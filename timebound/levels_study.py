"""The filter-levels study: what each level of the a-trous filter is worth.

Where the whole filter does not fit the time left, the filter runs fewer
levels (:data:`timebound.reconstruct.LEVELS`). This study measures whether
that is worth it: films traced under budgets that leave one to three samples
a pixel are reconstructed from the same samples with ``fill`` and with the
filter at every number of levels, so that the timing of the renders stays
out of the comparison.
"""

from __future__ import annotations

import numpy as np

from .fill_study import ROOT, SHARED, warm_cell

#: (scene file, its parameters, budget in seconds): the scenes of the error
#: study at budgets that trace one to three samples a pixel on 2 cores.
CELLS = (("scenes/cornell-box.xml", {"res": "128"}, 0.02),
         ("scenes/two-spheres.xml", {}, 0.05),
         ("scenes/env-lit.xml", {}, 0.05),
         (str(SHARED / "spd" / "teapot.nff"), {}, 0.25))


def cells() -> list:
    """The cells whose scene file is here (the classic ones need shared/)."""
    return [cell for cell in CELLS if (ROOT / cell[0]).exists()]


def study(rounds: int, reps: int, progress=print, ref_spp: int = 512) -> str:
    import timebound
    from timebound import metrics, reconstruct

    seeds = max(3, rounds * reps)
    levels = range(1, reconstruct.LEVELS + 1)
    lines = [f"Renders under a budget (`reconstruct='filter'`, after `timebound.warmup`), "
             f"{seeds} seeds a cell; the film of each reconstructed with `fill` and with the "
             f"filter at 1 to {reconstruct.LEVELS} levels. Median relMSE against Mitsuba "
             f"`path` at {ref_spp} spp; spp: the camera samples traced a pixel.", "",
             "| scene | budget (s) | spp | `fill` | "
             + " | ".join(f"{n} level{'s' if n > 1 else ''}" for n in levels) + " |",
             "|---|---|---|---|" + "---|" * len(levels)]
    for name, params, budget in cells():
        path = ROOT / name
        progress(f"filter levels: {path.name} at {budget:g} s")
        scene, ref = warm_cell(path, params, ref_spp, "filter")
        kernel = reconstruct.film_kernel(scene.sensors()[0].film().rfilter())
        errors = {method: [] for method in ["fill", *levels]}
        spp = []
        for seed in range(seeds):
            result = timebound.render(scene, budget=budget, spp=4096, seed=seed,
                                      reconstruct="filter")
            raw, weights = result.raw, result.coverage.astype(np.float32)
            spp.append(result.report.samples_traced / weights.size)
            guides = reconstruct.Guides(raw[..., :3], result.stats, kernel)
            for method in errors:
                image = (reconstruct.reconstruct("fill", raw, weights, guides)[0]
                         if method == "fill" else
                         reconstruct.reconstruct("filter", raw, weights, guides, kernel,
                                                 levels=method)[0])
                errors[method].append(metrics.relmse(image[..., :3], ref))
        label = " ".join([f"`{path.name}`"] + [f"{k}={v}" for k, v in params.items()])
        lines.append(f"| {label} | {budget:g} | {np.median(spp):.2f} | "
                     + " | ".join(f"{np.median(errors[m]):.4g}" for m in errors) + " |")
    return "\n".join(lines)
