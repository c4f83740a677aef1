"""The adaptive sampling study: ``adaptive`` against ``weight`` at equal spp.

Both trace the same number of camera samples a pixel on average, to the
end (no budget), so the comparison is of where the samples go, not of how
fast they are traced: ``weight`` gives every pixel ``spp``, ``adaptive``
spreads the later passes by estimated noise (timebound.policies). The
error study compares them under a deadline.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
#: (scene, its parameters) of the study, and the samples a pixel.
SCENES = (("cornell-box.xml", {"res": "128"}), ("two-spheres.xml", {}), ("env-lit.xml", {}),
          ("mirror-room.xml", {}))
SPP = (9, 33)


def study(rounds: int, reps: int, progress=print, ref_spp: int = 512) -> str:
    import timebound
    from timebound import metrics
    from timebound.reference import load_scene_file, reference

    seeds = max(3, rounds * reps)
    lines = [f"Complete renders (no budget, `reconstruct='none'`) at equal spp, {seeds} seeds; "
             f"median relMSE against Mitsuba `path` at {ref_spp} spp. `adaptive` spreads "
             f"its passes after the fourth by estimated noise; `weight` samples evenly.", "",
             "| scene | spp | weight | adaptive | adaptive / weight | samples a pixel, "
             "fewest-most (adaptive) |", "|---|---|---|---|---|---|"]
    for name, params in SCENES:
        progress(f"adaptive: {name}")
        path = ROOT / "scenes" / name
        scene = load_scene_file(path, params)
        max_depth = timebound.api.scene_options(scene).get("max_depth", -1)
        ref, _ = reference(path, spp=ref_spp, max_depth=max_depth, params=params)
        for spp in SPP:
            errors = {"weight": [], "adaptive": []}
            spread = []
            for seed in range(seeds):
                for policy in errors:
                    result = timebound.render(scene, spp=spp, seed=seed, policy=policy,
                                              reconstruct="none")
                    errors[policy].append(metrics.relmse(result.image, ref))
                    if policy == "adaptive":
                        counts = result.features.samples
                        spread.append((counts.min(), counts.max()))
            w, a = np.median(errors["weight"]), np.median(errors["adaptive"])
            low, high = np.median([s[0] for s in spread]), np.median([s[1] for s in spread])
            lines.append(f"| `{name}` | {spp} | {w:.4g} | {a:.4g} | {a / w:.2f} | "
                         f"{low:.0f}-{high:.0f} |")
    return "\n".join(lines)
