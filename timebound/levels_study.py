"""The filter-levels study: what each level of the a-trous filter is worth.

Where the whole filter does not fit the time left, the filter runs fewer
levels (:data:`timebound.reconstruct.LEVELS`). This study measures whether
that is worth it, and what ``auto`` needs to know to weigh the filter
against the samples its time would trace (``FILTER_GAIN``, from films of
FILTER_FULL_SPP samples a pixel or more, and how the gain fades on sparser
ones, ``filter_gain``): films traced under budgets that leave a tenth of a
sample a pixel to two are reconstructed from the same samples with ``fill``
and with the filter at every number of levels, so that the timing of the
renders stays out of the comparison.
"""

from __future__ import annotations

import numpy as np

from . import identity
from .fill_study import ROOT, SHARED, warm_cell

#: (scene file, its parameters, budget in seconds): the scenes of the error
#: study at budgets that trace from a tenth of a sample a pixel to two on
#: 2 cores (the spp column says what each traced).
CELLS = (("scenes/cornell-box.xml", {"res": "128"}, 0.02),
         ("scenes/cornell-box.xml", {"res": "128"}, 0.05),
         ("scenes/two-spheres.xml", {}, 0.02),
         ("scenes/two-spheres.xml", {}, 0.05),
         ("scenes/two-spheres.xml", {}, 0.06),
         ("scenes/env-lit.xml", {}, 0.02),
         ("scenes/env-lit.xml", {}, 0.03),
         ("scenes/env-lit.xml", {}, 0.05),
         (str(SHARED / "spd" / "teapot.nff"), {}, 0.05),
         (str(SHARED / "spd" / "teapot.nff"), {}, 0.2),
         (str(SHARED / "tachyon" / "sc98.dat"), {}, 0.25))


def cells() -> list:
    """The cells whose scene file is here (the classic ones need shared/)."""
    return [cell for cell in CELLS if (ROOT / cell[0]).exists()]


def study(rounds: int, reps: int, progress=print, ref_spp: int = 512) -> str:
    import timebound
    from timebound import gain, metrics, reconstruct

    seeds = max(3, rounds * reps)
    levels = range(1, reconstruct.LEVELS + 1)
    lines = [f"Renders under a budget (`reconstruct='filter'`, after `timebound.warmup`), "
             f"{seeds} seeds a cell; the film of each reconstructed with `fill` and with the "
             f"filter at 1 to {reconstruct.LEVELS} levels. Median relMSE against Mitsuba "
             f"`path` at {ref_spp} spp; spp: the camera samples traced a pixel.", "",
             "| scene | budget (s) | spp | `fill` | "
             + " | ".join(f"{n} level{'s' if n > 1 else ''}" for n in levels)
             + " | measured on the scene, 1 and 5 levels |",
             "|---|---|---|---|" + "---|" * len(levels) + "---|"]
    gains = []              # (spp, each level's error over fill's, the scene's measured gain)
    for name, params, budget in cells():
        path = ROOT / name
        progress(f"filter levels: {path.name} at {budget:g} s")
        scene, ref = warm_cell(path, params, ref_spp, "filter")
        kernel = reconstruct.film_kernel(scene.sensors()[0].film().rfilter())
        measured = gain.measure(scene)      # (as timebound.warmup measures it for auto)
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
                     + " | ".join(f"{np.median(errors[m]):.4g}" for m in errors)
                     + f" | {measured[0]:.3f}, {measured[-1]:.3f} |")
        gains.append((np.median(spp), [np.median(errors[n]) / np.median(errors["fill"])
                                       for n in levels], measured))
        gain.forget(identity.scene_key(scene))
    lines += ["", _gains(gains)]
    return "\n".join(lines)


def _gains(gains: list) -> str:
    """The largest ratio of each number of levels to ``fill`` on the films
    of FILTER_FULL_SPP samples a pixel or more (what ``FILTER_GAIN``
    holds), and on the sparser ones the largest excess of a ratio over
    :func:`~timebound.reconstruct.filter_gain` (at most 0: the envelope
    holds); then the largest excess over what ``auto`` expects from the
    gain measured on the scene, on every film."""
    from timebound import reconstruct
    full, in_use = reconstruct.FILTER_FULL_SPP, reconstruct.FILTER_GAIN
    dense = [g for spp, g, _ in gains if spp >= full]
    largest = (", ".join(f"{max(g[n] for g in dense):.2f}" for n in range(len(in_use)))
               if dense else "no cell")
    excess = [g[n] - reconstruct.filter_gain(n + 1, spp)
              for spp, g, _ in gains if spp < full for n in range(len(in_use))]
    scene_excess = [(g[n] - reconstruct.filter_gain(n + 1, spp, measured), n + 1, spp)
                    for spp, g, measured in gains for n in range(len(in_use))]
    worst = max(scene_excess, default=None)
    return (f"The largest ratio of each number of levels (1 to {len(in_use)}) to `fill`, on "
            f"films of {full:g} samples a pixel or more: {largest} (`FILTER_GAIN`: "
            f"{', '.join(f'{g:g}' for g in in_use)}). On sparser films, a ratio less the "
            f"gain `filter_gain` expects at that spp: at most "
            + (f"{max(excess):+.3f}" if excess else "no cell") + ". A ratio less the gain "
            f"`auto` expects from the one measured on the scene (times {reconstruct.GAIN_MARGIN:g},"
            f" fading below {full:g} spp), on every film: at most "
            + (f"{worst[0]:+.3f} ({worst[1]} levels at {worst[2]:.2f} spp)" if worst
               else "no cell") + ".")
