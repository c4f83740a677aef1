"""The wave-cost study: what a wave of the default policy costs before it
traces anything, on the classic scenes.

A wave's graph calls the code of every BSDF and shape object alive in the
process (Dr.Jit's symbolic calls trace each registered instance), and the
classic BSDF's code is Python. This study measures the wave's cost on the
scene as the reader builds it (one shape per sphere, one classic BSDF per
material), as ``timebound.load`` gives it (the opaque spheres of a material
one shape, :func:`timebound.scenes.spheres.batch_spheres`; one classic BSDF
per kind, :func:`timebound.classic.share_materials`), and with another
scene alive beside it; and the waves replayed (:mod:`timebound.frozen`, the
default) against traced anew.
"""

from __future__ import annotations

import json
import subprocess
import sys

import numpy as np

from .fill_study import ROOT, SHARED

#: How a case loads its scene: the reader's dict as it is, or timebound.load.
LOADINGS = {"as read": "as the reader builds it", "loaded": "`timebound.load`"}

#: How a case's waves run: replayed (dr.freeze) or traced anew.
WAVES = {"replayed": "replayed", "traced": "traced anew"}

#: (scene file, loading, a scene kept alive beside it, as read, or None, waves).
CASES = (("spd/teapot.nff", "as read", None, "traced"),
         ("spd/teapot.nff", "loaded", None, "traced"),
         ("spd/teapot.nff", "loaded", None, "replayed"),
         ("tachyon/sc98.dat", "as read", None, "traced"),
         ("tachyon/sc98.dat", "loaded", None, "traced"),
         ("tachyon/sc98.dat", "loaded", None, "replayed"),
         ("spd/balls.nff", "as read", None, "traced"),
         ("spd/balls.nff", "loaded", None, "traced"),
         ("spd/balls.nff", "loaded", None, "replayed"),
         ("tachyon/sc98.dat", "loaded", "spd/balls.nff", "traced"),
         ("tachyon/sc98.dat", "loaded", "spd/balls.nff", "replayed"))


def cases() -> list:
    """The cases whose scene files are here (they need shared/)."""
    return [case for case in CASES
            if all((SHARED / name).exists() for name in case[:3:2] if name)]


def _as_read(path):
    import mitsuba as mi
    from timebound.scenes import to_dict
    return mi.load_dict(to_dict(path), parallel=False)


def worker(args) -> None:
    """One case in its own process: the waves' median costs, as JSON."""
    import timebound
    from timebound import bench, frozen
    frozen.ENABLED = args.waves == "replayed"
    path = SHARED / args.scene
    scene = timebound.load(path) if args.loading == "loaded" else _as_read(path)
    # Held until the waves are measured: its objects are registered as long.
    alive = _as_read(SHARED / args.alive) if args.alive != "-" else None
    max_depth = timebound.api.scene_options(scene).get("max_depth", -1)
    costs = bench._paths_wave_costs(scene, max_depth)
    print(json.dumps({"shapes": len(scene.shapes()),
                      "bsdfs": len({id(shape.bsdf()) for shape in scene.shapes()}),
                      "alive_shapes": len(alive.shapes()) if alive is not None else 0,
                      "costs": costs}))


def study(rounds: int, reps: int, progress=print) -> str:
    from .bench import PROFILE_WAVES
    runs: dict[int, list] = {}
    for round_ in range(rounds):
        for index, (scene, loading, alive, waves) in enumerate(cases()):
            progress(f"wave cost: {scene} {loading}{' beside ' + alive if alive else ''}, "
                     f"{waves} (round {round_ + 1})")
            cmd = [sys.executable, "-m", "timebound.bench", "_wave_cost", "--scene", scene,
                   "--loading", loading, "--alive", alive or "-", "--waves", waves]
            out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
            runs.setdefault(index, []).append(json.loads(out.stdout.strip().splitlines()[-1]))
    lines = [f"A wave of the default policy (`paths`), median over the waves of a render of "
             f"waves that size, then over {rounds} rounds, each case in a process of its own: "
             "the Python that builds the wave's graph (none where it is replayed), and the "
             "whole wave.", "",
             "| scene | loaded | waves | shapes | BSDF objects | "
             + " | ".join(f"{lanes} lanes: Python (ms) | whole wave (ms)"
                          for lanes in PROFILE_WAVES) + " |",
             "|---|---|---|---|---|" + "---|---|" * len(PROFILE_WAVES)]
    for index, (scene, loading, alive, waves) in enumerate(cases()):
        results = runs[index]
        cells = []
        for lanes in PROFILE_WAVES:
            for part in ("python", "wave"):
                cells.append(f"{np.median([r['costs'][str(lanes)][part] for r in results]):.2f}")
        beside = (f", `{alive.split('/')[-1]}` as read alive beside it "
                  f"({results[0]['alive_shapes']} shapes)" if alive else "")
        lines.append(f"| `{scene.split('/')[-1]}` | {LOADINGS[loading]}{beside} | "
                     f"{WAVES[waves]} | "
                     f"{results[0]['shapes']} | {results[0]['bsdfs']} | "
                     + " | ".join(cells) + " |")
    if not cases():
        lines.append(f"(no case: the classic scenes are not in {SHARED})")
    return "\n".join(lines)
