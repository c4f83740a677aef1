"""The wave-cost study: what a wave of the default policy costs before it
traces anything, on the classic scenes.

A wave's graph calls the code of every BSDF and shape object alive in the
process (Dr.Jit's symbolic calls trace each registered instance), and the
classic BSDF's code is Python. This study measures the wave's cost with one
classic BSDF per material (the scene as the reader builds it), with one per
kind (:func:`timebound.classic.share_materials`, what ``timebound.load``
gives), and with another scene alive beside it.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from .fill_study import ROOT, SHARED

#: (case name, scene file, how it is loaded, a scene kept alive beside it or None).
CASES = (("one BSDF per material", "spd/teapot.nff", "per-material", None),
         ("one BSDF per kind", "spd/teapot.nff", "shared", None),
         ("one BSDF per material", "tachyon/sc98.dat", "per-material", None),
         ("one BSDF per kind", "tachyon/sc98.dat", "shared", None),
         ("one BSDF per kind, `balls.nff` alive", "tachyon/sc98.dat", "shared",
          "spd/balls.nff"))


def cases() -> list:
    """The cases whose scene files are here (they need shared/)."""
    return [case for case in CASES
            if all((SHARED / name).exists() for name in case[1::2] if name)]


def worker(args) -> None:
    """One case in its own process: the waves' median costs, as JSON."""
    import timebound
    from timebound import bench
    from timebound.scenes import load_scene
    path = SHARED / args.scene
    scene = timebound.load(path) if args.loading == "shared" else load_scene(path)[0]
    # Held until the waves are measured: its objects are registered as long.
    alive = timebound.load(SHARED / args.alive) if args.alive != "-" else None
    bsdfs = len({id(shape.bsdf()) for shape in scene.shapes()})
    max_depth = timebound.api.scene_options(scene).get("max_depth", -1)
    costs = bench._paths_wave_costs(scene, max_depth)
    print(json.dumps({"bsdfs": bsdfs, "costs": costs,
                      "alive_shapes": len(alive.shapes()) if alive is not None else 0}))


def study(rounds: int, reps: int, progress=print) -> str:
    from .bench import PROFILE_WAVES
    runs: dict[int, list] = {}
    for round_ in range(rounds):
        for index, (name, scene, loading, alive) in enumerate(cases()):
            progress(f"wave cost: {scene}, {name} (round {round_ + 1})")
            cmd = [sys.executable, "-m", "timebound.bench", "_wave_cost", "--scene", scene,
                   "--loading", loading, "--alive", alive or "-"]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
            runs.setdefault(index, []).append(json.loads(out.stdout.strip().splitlines()[-1]))
    lines = [f"A wave of the default policy (`paths`), median over the waves of a render of "
             f"waves that size, then over {rounds} rounds, each case in a process of its own: "
             "the Python that builds the wave's graph, and the whole wave.", "",
             "| scene | classic BSDFs | BSDF objects | "
             + " | ".join(f"{lanes} lanes: Python (ms) | whole wave (ms)"
                          for lanes in PROFILE_WAVES) + " |",
             "|---|---|---|" + "---|---|" * len(PROFILE_WAVES)]
    for index, (name, scene, _, _) in enumerate(cases()):
        results = runs[index]
        cells = []
        for lanes in PROFILE_WAVES:
            for part in ("python", "wave"):
                cells.append(f"{np.median([r['costs'][str(lanes)][part] for r in results]):.2f}")
        lines.append(f"| `{scene.split('/')[-1]}` | {name} | {results[0]['bsdfs']} | "
                     + " | ".join(cells) + " |")
    if not cases():
        lines.append(f"(no case: the classic scenes are not in {SHARED})")
    return "\n".join(lines)
