"""Benchmarks, run as ``timebound bench STUDY`` (``make bench`` runs them all).

Every figure is measured side by side in one run on one machine: each
method runs in a process of its own (so that peak memory is its own),
methods alternate round after round (so that a slow spell of the machine
hits them alike), and the tables give medians over all timed runs.

Studies:
* ``equal-spp``: a complete render at equal spp, timebound against Mitsuba's
  ``path``: time and peak memory.
* ``profile``: where the time of a complete render goes, per stage of a wave
  (Dr.Jit's kernel history), next to Mitsuba's ``path`` as a megakernel and
  as Mitsuba's own wavefront (loop recording off).
* ``error``: run time against error: scenes x budgets x methods x seeds, each
  image measured against a converged ``path`` reference; a CSV, a table of
  medians and plots of error against time.
* ``specialize``: complete renders and renders under a fixed budget with
  every switch of the scene analysis, every one but each in turn, and none,
  on scenes where they apply.
* ``selection``: the cost of choosing the highest-priority half of a pool of
  1M records (the ``weight`` policy), against the wave it feeds.
* ``load``: reading the SPD's and Tachyon's scene files, reader and scene
  build apart.
* ``accumulation``: float32 against float64 radiance, and deferred light
  subtracted when blocked against kept apart, on a path whose shadow rays
  towards a light up to 1e12 times brighter are all blocked.
* ``stress``: the stress suite's scenes rendered to completion: what the
  kernels' guards dropped, negative pixels, deferred against immediate.
* ``deadline``: renders under budgets from 20 ms to 2 s with warm kernels, on
  an idle machine and with a second process busy on one core: overshoot and
  the share of the budget used.
* ``hole-filling``: renders whose first pass a tiny budget cuts, their
  holes left black, filled by plain pull-push and by the capped one of ``fill``.
* ``filter-levels``: films of a tenth of a sample a pixel to two
  reconstructed with ``fill`` and with the filter at every number of its
  levels, and the largest ratio of each to ``fill`` (``FILTER_GAIN``).
* ``adaptive``: the ``adaptive`` policy against ``weight`` at equal spp,
  complete renders: where the samples go, apart from how fast.
* ``wave-cost``: what a wave costs on the classic scenes as the readers
  build them, as ``timebound.load`` gives them (spheres batched, classic
  BSDFs shared), and with another scene alive beside it.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from . import (accumulation, adaptive_study, fill_study, levels_study, lights_study, stress,
               wave_cost_study)

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS_MD = ROOT / "BENCHMARKS.md"

EQUAL_SPP_METHODS = {
    "path": {},
    "timebound (default: paths)": {},
    "timebound, weight": {"policy": "weight"},
    "timebound, weight, immediate shadows": {"policy": "weight", "shadows": "immediate"},
    "timebound, weight, pool 2^18": {"policy": "weight", "pool_capacity": 1 << 18},
    "timebound, weight, pool 2^17": {"policy": "weight", "pool_capacity": 1 << 17},
}


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


DEADLINE_SCENES = ("cornell-box.xml", "two-spheres.xml", "env-lit.xml")
DEADLINE_BUDGETS = (0.02, 0.05, 0.1, 0.25, 0.5, 1.0, 2.0)


def deadline_worker(args) -> None:
    """One scene in its own process: warm up, then renders under each budget."""
    import timebound

    scene = timebound.load(ROOT / "scenes" / args.scene)
    timebound.warmup(scene)
    rows = []
    for budget in DEADLINE_BUDGETS:
        reps = args.reps * (3 if budget <= 0.25 else 1)
        for rep in range(reps):
            r = timebound.render(scene, budget=budget, spp=4096, seed=rep).report
            rows.append({"budget": budget, "elapsed": r.elapsed, "overshoot": r.overshoot,
                         "cold": r.cold, "waves": r.waves, "completed": r.completed,
                         "reconstruction": r.reconstruction,
                         "reconstruct_s": r.reconstruction_time})
    print(json.dumps(rows))


def deadline(rounds: int, reps: int, progress=print) -> str:
    rows = {"idle": [], "one core busy": []}
    for r in range(rounds):
        for load in rows:
            for scene in DEADLINE_SCENES:
                progress(f"deadline: round {r + 1}/{rounds}, {scene}, {load}")
                busy = None
                if load != "idle":
                    busy = subprocess.Popen([sys.executable, "-c", "while True: pass"])
                try:
                    cmd = [sys.executable, "-m", "timebound.bench", "_deadline", "--scene",
                           scene, "--reps", str(reps)]
                    out = subprocess.run(cmd, check=True, capture_output=True, text=True,
                                         cwd=ROOT)
                finally:
                    if busy is not None:
                        busy.kill()
                        busy.wait()
                rows[load] += [dict(row, scene=scene)
                               for row in json.loads(out.stdout.strip().splitlines()[-1])]
    lines = [f"Scenes {', '.join(f'`{s}`' for s in DEADLINE_SCENES)}; 4096 spp planned "
             f"(the budget always binds); after `timebound.warmup`; {rounds} rounds, "
             f"{3 * reps} renders per scene and budget up to 0.25 s, {reps} above. "
             f"Target: p99 overshoot <= max(5 ms, 3% of the budget), median use >= 90%. "
             f"Default options, so reconstruction (`auto`) is inside the budget: the last "
             f"columns say what it used and its median time.",
             "",
             "| machine load | budget (s) | renders | median elapsed / budget | "
             "p99 overshoot (ms) | max overshoot (ms) | bound (ms) | cold renders | "
             "reconstruction | median reconstruction (ms) |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for load, data in rows.items():
        for budget in DEADLINE_BUDGETS:
            sel = [row for row in data if row["budget"] == budget]
            over = np.array([row["overshoot"] for row in sel]) * 1e3
            use = np.median([row["elapsed"] / budget for row in sel])
            bound = max(5.0, 30.0 * budget)
            used = "/".join(sorted({row["reconstruction"] for row in sel}))
            recon_ms = np.median([row["reconstruct_s"] for row in sel]) * 1e3
            lines.append(f"| {load} | {budget:g} | {len(sel)} | {use:.3f} | "
                         f"{np.percentile(over, 99):.1f} | {over.max():.1f} | {bound:.1f} | "
                         f"{sum(row['cold'] for row in sel)} | {used} | {recon_ms:.1f} |")
    return "\n".join(lines)


def profile_worker(args) -> None:
    """Kernel time per stage of a complete render, and Mitsuba's path both
    ways, in this process (run with the machine otherwise idle)."""
    import drjit as dr
    import mitsuba as mi
    import timebound
    from timebound import scheduler

    scene = timebound.load(ROOT / "scenes" / args.scene)
    stage_ms = {}

    clock = [time.perf_counter()]

    def collect(name):
        now = time.perf_counter()
        stage_ms[name] = stage_ms.get(name, 0.0) + (now - clock[0]) * 1e3
        clock[0] = now

    def timed(name, fn):
        def wrapper(*a, **k):
            dr.sync_thread()
            collect("other")
            out = fn(*a, **k)
            dr.eval(out, a[0].block.tensor())  # a[0]: the stages; the splat writes the block
            dr.sync_thread()
            collect(name)
            return out
        return wrapper

    class Profiled(scheduler.WaveStages):
        pass
    for name in ("spawn", "bounce", "splat"):
        setattr(Profiled, name, timed(name, getattr(scheduler.WaveStages, name)))
    scheduler.WaveStages = Profiled
    timebound.render(scene, spp=args.spp, max_depth=args.max_depth, policy="weight")
    stage_ms.clear()
    t0 = clock[0] = time.perf_counter()
    timebound.render(scene, spp=args.spp, max_depth=args.max_depth, policy="weight")
    collect("other")
    wall = time.perf_counter() - t0
    stages = dict(stage_ms)
    scheduler.WaveStages = Profiled.__mro__[1]  # the paths renders below run unwrapped
    timebound.render(scene, spp=args.spp, max_depth=args.max_depth)
    t0 = time.perf_counter()
    timebound.render(scene, spp=args.spp, max_depth=args.max_depth)
    result = {"timebound_wall_s": wall, "stages_ms": stages,
              "paths_wall_s": time.perf_counter() - t0}
    result["paths_wave_ms"] = _paths_wave_costs(scene, args.max_depth)
    integrator = mi.load_dict({"type": "path", "max_depth": args.max_depth})
    for mode, record in (("path megakernel", True), ("path wavefront", False)):
        dr.set_flag(dr.JitFlag.LoopRecord, record)
        mi.render(scene, integrator=integrator, spp=4)
        times = []
        for _ in range(3):
            t0 = time.perf_counter()
            dr.eval(mi.render(scene, integrator=integrator, spp=args.spp))
            dr.sync_thread()
            times.append(time.perf_counter() - t0)
        result[mode + "_s"] = float(np.median(times))
    dr.set_flag(dr.JitFlag.LoopRecord, True)
    print(json.dumps(result))


#: Wave sizes whose time the profile splits into Python and the rest.
PROFILE_WAVES = (1024, 65536)


def _paths_wave_costs(scene, max_depth: int) -> dict:
    """Median milliseconds of a wave of the default policy, for each of
    PROFILE_WAVES lanes: the Python that builds its graph (spawn, the path
    loop, splat: traced anew every wave) and the whole wave (that, the
    kernel's launch and run, the counts read back)."""
    import timebound
    from timebound import pool, scheduler
    building = [0.0]

    def built(fn):
        def wrapper(*a, **k):
            t0 = time.perf_counter()
            out = fn(*a, **k)
            building[0] += time.perf_counter() - t0
            return out
        return wrapper

    def wave(self, *a, **k):
        building[0] = 0.0
        t0 = time.perf_counter()
        out = trace(self, *a, **k)
        waves.append((time.perf_counter() - t0, building[0]))
        return out
    trace, stages = pool.Pool.trace_whole_paths, scheduler.WaveStages
    built_stages = type("BuiltStages", (stages,), {name: built(getattr(stages, name))
                                                   for name in ("spawn", "paths", "splat")})
    scheduler.WaveStages, pool.Pool.trace_whole_paths = built_stages, wave
    costs = {}
    try:
        for lanes in PROFILE_WAVES:
            waves = []
            for _ in range(2):                # (the first render compiles)
                waves.clear()
                timebound.render(scene, spp=max(1, 64 * lanes // 65536), wave_size=lanes,
                                 max_depth=max_depth)
            costs[lanes] = {"python": float(np.median([b for _, b in waves])) * 1e3,
                            "wave": float(np.median([w for w, _ in waves])) * 1e3}
    finally:
        scheduler.WaveStages, pool.Pool.trace_whole_paths = stages, trace
    return costs


def profile(rounds: int, reps: int, scene: str = "cornell-box.xml", spp: int = 64,
            max_depth: int = 8, progress=print) -> str:
    progress("profile: one complete render per stage, and Mitsuba's path both ways")
    cmd = [sys.executable, "-m", "timebound.bench", "_profile", "--scene", scene, "--spp",
           str(spp), "--max-depth", str(max_depth)]
    out = json.loads(subprocess.run(cmd, check=True, capture_output=True, text=True,
                                    cwd=ROOT).stdout.strip().splitlines()[-1])
    stages = out["stages_ms"]
    rows = [("camera records born (ray generation, RNG seeding)", stages.get("spawn", 0.0)),
            ("bounce (intersect, emission, light sampling, shadow tests, BSDF, RR)",
             stages.get("bounce", 0.0)),
            ("splat of finished paths (ImageBlock.put)", stages.get("splat", 0.0)),
            ("the rest: Python, scatter of new records, gather/scatter of subset waves, "
             "compress, counts, develop", stages.get("other", 0.0))]
    total = sum(ms for _, ms in rows)
    lines = [f"Scene `{scene}`, {spp} spp, `max_depth` {max_depth}, policy `weight` (one "
             "bounce per wave, the stages below). Wall time per stage of one complete "
             "render, each stage evaluated and synchronised on its own (which splits a "
             "few fused kernels, so the total exceeds a normal render's); Mitsuba's "
             "`path` in the same process, median of 3.", "",
             "| stage | wall time (ms) | share |", "|---|---|---|"]
    lines += [f"| {name} | {ms:.0f} | {ms / total:.0%} |" for name, ms in rows]
    lines += ["", "| render | wall time (s) |", "|---|---|",
              f"| timebound `weight`, stages synchronised one by one | "
              f"{out['timebound_wall_s']:.3f} |",
              f"| timebound `paths` (default; whole paths per kernel) | "
              f"{out['paths_wall_s']:.3f} |",
              f"| Mitsuba `path`, megakernel | {out['path megakernel_s']:.3f} |",
              f"| Mitsuba `path`, wavefront (loop recording off) | "
              f"{out['path wavefront_s']:.3f} |",
              "", "A wave of `paths` (whole paths, the default policy), median over the "
              "waves of a render of waves that size: the Python that builds its graph "
              "(spawn, the path loop, splat; traced anew every wave), and the whole wave "
              "(that, the kernel's launch and run, the counts read back).", "",
              "| lanes | Python building the graph (ms) | whole wave (ms) |", "|---|---|---|"]
    lines += [f"| {lanes} | {cost['python']:.2f} | {cost['wave']:.2f} |"
              for lanes, cost in out["paths_wave_ms"].items()]
    return "\n".join(lines)


SPD = ROOT.parent / "shared" / "scenes" / "spd"
TACHYON = ROOT.parent / "shared" / "scenes" / "tachyon"
ERROR_SCENES = {"cornell-box.xml": {"res": "128"}, "two-spheres.xml": {}, "env-lit.xml": {}}
for classic_scene in (SPD / "teapot.nff", TACHYON / "sc98.dat"):
    if classic_scene.exists():
        ERROR_SCENES[str(classic_scene)] = {}


def _scene_path(name: str) -> Path:
    return Path(name) if os.path.isabs(name) else ROOT / "scenes" / name
ERROR_BUDGETS = (0.02, 0.05, 0.1, 0.25, 0.5, 1.0, 2.0)
#: Methods of the error study: timebound's render options (the default
#: policy, each way of reconstructing; the other policies with holes filled
#: only, so that their columns compare orders of work), or a Mitsuba baseline.
#: The others plan 4096 samples a pixel, so that the budget binds; scanline
#: and random, whose orders take each pixel's samples one after another,
#: one, as Tachyon renders a frame (at 4096 they reached a few thousand
#: pixels in 2 s).
ERROR_METHODS = {
    "auto": {},
    "none": {"reconstruct": "none"},
    "filter": {"reconstruct": "filter"},
    "blur": {"reconstruct": "blur"},
    "oidn": {"reconstruct": "oidn"},
    "weight": {"policy": "weight", "reconstruct": "fill"},
    "adaptive": {"policy": "adaptive", "reconstruct": "fill"},
    "scanline": {"policy": "scanline", "reconstruct": "fill", "spp": 1},
    "random": {"policy": "random", "reconstruct": "fill", "spp": 1},
    "mitsuba-progressive": None,
    "mitsuba-spp": None,
}
DOCS = ROOT / "docs" / "bench"
DEFAULT_METHOD = "auto"


def error_worker(args) -> None:
    """One method in its own process, over every scene, budget and seed."""
    import timebound
    from timebound import baselines, metrics
    from timebound.reference import load_scene_file, reference

    rows = []
    for name, params in ERROR_SCENES.items():
        path = _scene_path(name)
        scene = load_scene_file(path, params)
        max_depth = timebound.api.scene_options(scene).get("max_depth", -1)
        ref, _ = reference(path, spp=args.ref_spp, max_depth=max_depth, params=params)
        if args.method.startswith("mitsuba"):
            spp_planner = baselines.SppPlanner(scene, max_depth)  # compiles path's kernel

            def run(budget, seed):
                if args.method == "mitsuba-spp":
                    return spp_planner(scene, budget, seed)
                return baselines.mitsuba_progressive(scene, budget, max_depth, seed)
        else:
            options = dict(ERROR_METHODS[args.method])
            spp = options.pop("spp", 4096)
            timebound.warmup(scene, **options)

            def run(budget, seed):
                r = timebound.render(scene, budget=budget, spp=spp, seed=seed, **options)
                return (r.image, r.report.elapsed, r.report.rays_total,
                        r.report.reconstruction, r.report.reconstruction_time,
                        r.report.estimated_relmse, r.report.reconstruction_reason,
                        len(r.report.wave_sizes), r.report.waves_recorded,
                        float(np.mean(r.coverage)))
        for budget in ERROR_BUDGETS:
            for seed in range(args.seeds):
                image, elapsed, work, *recon = run(budget, seed)
                reconstruction, recon_s, estimate, reason, waves, recorded, coverage = recon or (
                    "", 0.0, None, "", None, None, None)
                rows.append({"scene": path.name, "method": args.method, "budget": budget,
                             "seed": seed, "elapsed": elapsed,
                             "reconstruction": reconstruction, "reconstruct_s": recon_s,
                             "estimated_relmse": estimate, "reason": reason, "waves": waves,
                             "waves_recorded": recorded, "coverage": coverage,
                             "overshoot": max(0.0, elapsed - budget),
                             "relmse": metrics.relmse(image, ref),
                             "rmse": metrics.rmse(image, ref),
                             "psnr": metrics.psnr(image, ref),
                             "flip": metrics.flip(image, ref), "work": work,
                             "peak_rss_mib": resource.getrusage(
                                 resource.RUSAGE_SELF).ru_maxrss / 1024})
    print(json.dumps(rows))


def error(rounds: int, reps: int, progress=print, ref_spp: int = 512) -> str:
    rows = []
    for method in ERROR_METHODS:
        progress(f"error: {method}")
        cmd = [sys.executable, "-m", "timebound.bench", "_error", "--method", method,
               "--seeds", str(max(1, reps)), "--ref-spp", str(ref_spp)]
        out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
        rows += json.loads(out.stdout.strip().splitlines()[-1])
    return error_report(rows, reps, ref_spp)


def error_report(rows: list, reps: int, ref_spp: int) -> str:
    """The error study's CSV, plots and tables from its rows."""
    import csv
    DOCS.mkdir(parents=True, exist_ok=True)
    with open(DOCS / "error.csv", "w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=list(rows[0]))
        writer.writeheader()
        writer.writerows(rows)
    _error_plots(rows)

    def median(scene, method, budget, key):
        return float(np.median([r[key] for r in rows if (r["scene"], r["method"], r["budget"])
                                == (scene, method, budget)]))
    names = [Path(name).name for name in ERROR_SCENES]
    scenes = ", ".join(f"`{Path(name).name}` {params or ''}" for name, params in ERROR_SCENES.items())
    def used(scene, budget):
        """The methods ``auto`` used at a budget, with their median time."""
        sel = [r for r in rows if (r["scene"], r["method"], r["budget"])
               == (scene, DEFAULT_METHOD, budget)]
        chosen = sorted({r["reconstruction"] for r in sel})
        return "/".join(chosen) + f" {np.median([r['reconstruct_s'] for r in sel]) * 1e3:.1f}"

    methods = list(ERROR_METHODS)
    header = ("| scene | budget (s) | " + " | ".join(methods)
              + " | auto used (ms) | auto / none | auto / Mitsuba progressive "
              "| Mitsuba progressive took (s) |")
    rule = "|---|---|" + "---|" * (len(methods) + 4)
    lines = [f"Scenes {scenes}; "
             f"each method in its own process after its warm-up; {max(1, reps)} seeds; "
             f"reference: Mitsuba `path`, {ref_spp} spp. `auto`, `none`, `filter`, `blur`, `oidn`: "
             f"the default policy with each `reconstruct`; `weight`, `adaptive`, `scanline`, "
             f"`random`: "
             f"those policies, holes filled only. Median relMSE (lower is better); the "
             f"last columns: what `auto` used and its median reconstruction time, and its "
             f"error over that of `none` and of Mitsuba progressive, and the median time "
             f"Mitsuba progressive took (at least one pass, however short the budget). "
             f"All rows: `docs/bench/error.csv`; plots: `docs/bench/error-*.png`.", "",
             *_error_goals(rows, median, names), "", header, rule]
    for key, title in (("relmse", "relMSE"), ("flip", "FLIP (HDR)")):
        if key != "relmse":
            lines += ["", f"Median {title}:", "", header, rule]
        for scene in names:
            for budget in ERROR_BUDGETS:
                vals = {m: median(scene, m, budget, key) for m in methods}
                auto = vals[DEFAULT_METHOD]
                lines.append(f"| {scene} | {budget:g} | " + " | ".join(
                    f"{vals[m]:.4g}" for m in methods)
                    + f" | {used(scene, budget)} | {auto / vals['none']:.2f} | "
                    f"{auto / vals['mitsuba-progressive']:.2f} | "
                    f"{median(scene, 'mitsuba-progressive', budget, 'elapsed'):.3f} |")
    return "\n".join(lines)


def _error_goals(rows, median, names, budgets=ERROR_BUDGETS) -> list:
    """The error study's goals, counted over its cells (median relMSE): at or
    below the best Mitsuba baseline, below half of it and 4x below Mitsuba
    progressive at budgets of one 1-spp pass or less (the pass: progressive's
    median time over its renders of one pass), at or below ``none``, 5x
    below scanline order where its median coverage is under half; and the
    cells where progressive took longer than the budget."""
    def one_pass(scene):
        times = [r["elapsed"] for r in rows if r["scene"] == scene
                 and r["method"] == "mitsuba-progressive" and r["work"] == 1]
        return float(np.median(times)) if times else 0.0
    cells = short = at_best = half = quarter = at_none = partial = below_scanline = 0
    overran = []
    for scene in names:
        pass_time = one_pass(scene)
        for budget in budgets:
            auto = median(scene, DEFAULT_METHOD, budget, "relmse")
            progressive = median(scene, "mitsuba-progressive", budget, "relmse")
            best = min(progressive, median(scene, "mitsuba-spp", budget, "relmse"))
            cells += 1
            at_best += auto <= best
            at_none += auto <= median(scene, "none", budget, "relmse")
            if budget <= pass_time:
                short += 1
                half += auto < best / 2
                quarter += auto <= progressive / 4
            if "scanline" in ERROR_METHODS and median(scene, "scanline", budget,
                                                       "coverage") < 0.5:
                partial += 1
                below_scanline += 5 * auto <= median(scene, "scanline", budget, "relmse")
            took = median(scene, "mitsuba-progressive", budget, "elapsed")
            if took > 1.1 * budget:
                overran.append(f"`{scene}` at {budget:g} s ({took:.3f} s)")
    lines = [f"Goals, in cells of median relMSE: `{DEFAULT_METHOD}` at or below the best "
             f"Mitsuba baseline in {at_best} of {cells}; at or below `none` in {at_none} of "
             f"{cells}; at budgets of one 1-spp pass or less ({short} cells), below half "
             f"the best baseline in {half} and 4x below Mitsuba progressive in {quarter}; "
             f"where scanline order left more than half the pixels without weight "
             f"({partial} cells), 5x below it in {below_scanline}."]
    if overran:
        lines.append(f"Mitsuba progressive took more than 1.1 times the budget (its first "
                     f"pass) in {len(overran)} cells, where its ratios compare `auto` at the "
                     f"budget with progressive at its longer time: {', '.join(overran)}.")
    return [" ".join(lines)]


def _error_plots(rows) -> None:
    try:
        import matplotlib
        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except ImportError:
        return
    for scene in sorted({r["scene"] for r in rows}):
        fig, ax = plt.subplots(figsize=(5, 3.6), dpi=100)
        for method in ERROR_METHODS:
            sel = [r for r in rows if r["scene"] == scene and r["method"] == method]
            budgets = sorted({r["budget"] for r in sel})
            med = [np.median([r["relmse"] for r in sel if r["budget"] == b]) for b in budgets]
            lo = [np.min([r["relmse"] for r in sel if r["budget"] == b]) for b in budgets]
            hi = [np.max([r["relmse"] for r in sel if r["budget"] == b]) for b in budgets]
            ax.plot(budgets, med, marker="o", label=method)
            ax.fill_between(budgets, lo, hi, alpha=0.15)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel("budget (s)")
        ax.set_ylabel("relMSE")
        ax.set_title(scene)
        ax.legend(fontsize=7)
        fig.tight_layout()
        fig.savefig(DOCS / f"error-{Path(scene).stem}.png")
        plt.close(fig)


def selection(rounds: int, reps: int, progress=print, capacity: int = 1 << 20) -> str:
    """Time the priority selection of a wave on a full pool of 1M records."""
    import drjit as dr
    import mitsuba as mi
    import timebound
    from timebound import scheduler
    from timebound.policies import WeightPolicy
    from timebound.pool import Pool

    progress("selection: 1M records, weight policy")
    scene = timebound.load(ROOT / "scenes" / "cornell-box.xml")
    # A full pool of its own (not the renders' spare one), random weights.
    pool = Pool(capacity)
    weights = np.random.default_rng(1).random(capacity, np.float32)
    pool.records.alive = dr.full(mi.Bool, True, capacity)
    pool.records.beta = mi.Color3f(mi.Float(weights), mi.Float(weights), mi.Float(weights))
    pool.n_alive = capacity
    dr.eval(pool.records)
    policy = WeightPolicy()
    policy.prepare(256, 256, 64, 0)
    times = []
    for _ in range(max(5, rounds * reps)):
        t0 = time.perf_counter()
        scheduler._select(pool, policy, capacity // 2, 0, 0)
        times.append(time.perf_counter() - t0)
    del pool
    timebound.render(scene, spp=16, policy="weight", pool_capacity=capacity)
    waves = timebound.render(scene, spp=64, policy="weight", pool_capacity=capacity).report
    full = [t for n, t in zip(waves.wave_sizes, waves.wave_times) if n == capacity]
    sel, wave = float(np.median(times)), float(np.median(full))
    return ("| what | median (ms) |\n|---|---|\n"
            f"| select the top 512K of 1M live records (priority kernel to integer keys, "
            f"readback, numpy partition for the threshold) | {sel * 1e3:.1f} |\n"
            f"| one in-place wave of 1M records on the Cornell box | {wave * 1e3:.1f} |\n"
            f"| selection / wave of the 512K records it selects (about half the wave) | "
            f"{sel / (wave / 2):.1%} |")


def worker(args) -> None:
    """One method in its own process: warm up, then time ``reps`` renders."""
    import drjit as dr
    import mitsuba as mi
    import timebound

    scene = timebound.load(ROOT / "scenes" / args.scene)
    rss_loaded = _rss_mib()
    options = json.loads(args.options)
    if args.method == "path":
        integrator = mi.load_dict({"type": "path", "max_depth": args.max_depth})

        def run():
            image = mi.render(scene, integrator=integrator, spp=args.spp)
            dr.eval(image)
            dr.sync_thread()
    else:
        def run():
            timebound.render(scene, spp=args.spp, max_depth=args.max_depth, **options)
    run()
    times = []
    for _ in range(args.reps):
        t0 = time.perf_counter()
        run()
        times.append(time.perf_counter() - t0)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    print(json.dumps({"times": times, "peak_rss_mib": peak, "rss_loaded_mib": rss_loaded}))


def _run_worker(method: str, options: dict, scene: str, spp: int, max_depth: int,
                reps: int) -> dict:
    cmd = [sys.executable, "-m", "timebound.bench", "_worker", "--method", method,
           "--options", json.dumps(options), "--scene", scene, "--spp", str(spp),
           "--max-depth", str(max_depth), "--reps", str(reps)]
    out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
    return json.loads(out.stdout.strip().splitlines()[-1])


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            names = [l.split(":", 1)[1].strip() for l in f if l.startswith("model name")]
        cpu = f"{names[0]}, {len(names)} logical cores" if names else cpu
    except OSError:
        pass
    import drjit
    import mitsuba
    return (f"{cpu}; {platform.system()} {platform.release()}; Python "
            f"{platform.python_version()}, Mitsuba {mitsuba.__version__}, Dr.Jit "
            f"{drjit.__version__}, LLVM backend")


def equal_spp(rounds: int, reps: int, scene: str = "cornell-box.xml", spp: int = 64,
              max_depth: int = 8, progress=print) -> str:
    results = {m: {"times": [], "peak": [], "above": []} for m in EQUAL_SPP_METHODS}
    for r in range(rounds):
        for method, options in EQUAL_SPP_METHODS.items():
            progress(f"equal-spp: round {r + 1}/{rounds}, {method}")
            out = _run_worker("path" if method == "path" else "timebound", options, scene,
                              spp, max_depth, reps)
            results[method]["times"] += out["times"]
            results[method]["peak"].append(out["peak_rss_mib"])
            results[method]["above"].append(out["peak_rss_mib"] - out["rss_loaded_mib"])
    base_t = np.median(results["path"]["times"])
    base_m = np.median(results["path"]["above"])
    base_p = np.median(results["path"]["peak"])
    lines = [
        f"Scene `{scene}`, {spp} spp, `max_depth` {max_depth}; {rounds} rounds of {reps} "
        f"timed renders per method after one warm-up render, each method in its own process.",
        "",
        "| method | median time (s) | min–max (s) | time / path | peak RSS (MiB) | "
        "peak RSS above loaded scene (MiB) | that / path |",
        "|---|---|---|---|---|---|---|",
    ]
    for method, res in results.items():
        t = np.median(res["times"])
        above = np.median(res["above"])
        lines.append(f"| {method} | {t:.3f} | {min(res['times']):.3f}–{max(res['times']):.3f} "
                     f"| {t / base_t:.2f} | {np.median(res['peak']):.0f} "
                     f"({np.median(res['peak']) / base_p:.2f}×) | {above:.0f} "
                     f"| {above / base_m:.2f} |")
    return "\n".join(lines)


SPECIALIZE_CASES = (("two-spheres.xml", "paths"), ("two-spheres.xml", "weight"),
                    ("lone-sphere.xml", "paths"), ("lone-sphere.xml", "weight"),
                    ("mirror-room.xml", "paths"), ("mirror-room.xml", "weight"))
#: The fixed budget at which the specialisation study measures the error.
SPECIALIZE_BUDGET = 0.1


def specialize_worker(args) -> None:
    """One set of switches in its own process: complete renders timed, then
    renders under SPECIALIZE_BUDGET scored against the scene's reference."""
    import timebound
    from timebound import metrics
    from timebound.reference import reference

    path = _scene_path(args.scene)
    scene = timebound.load(path)
    ref, _ = reference(path, spp=args.ref_spp, max_depth=8)
    options = {"policy": args.policy, "specialize": json.loads(args.allow), "max_depth": 8}
    timebound.warmup(scene, **options)
    times, errors = [], []
    for rep in range(args.reps):
        t0 = time.perf_counter()
        report = timebound.render(scene, spp=32, seed=rep, **options).report
        times.append(time.perf_counter() - t0)
    for rep in range(args.reps):
        result = timebound.render(scene, budget=SPECIALIZE_BUDGET, spp=4096, seed=rep,
                                  reconstruct="fill", **options)
        errors.append(metrics.relmse(result.image, ref))
    print(json.dumps({"times": times, "relmse": errors, "kernel": report.largest_kernel}))


def specialize(rounds: int, reps: int, progress=print, ref_spp: int = 512) -> str:
    """Each switch measured against the same renders without it: every
    switch the scene allows, every one but each in turn, and none."""
    import timebound
    lines = ["Renders with every switch the analysis allows, with every one but the "
             "named switch, and with none (`specialize=False`), each set in its own "
             "process, alternating: the median time of a complete render (32 spp, "
             f"`max_depth` 8) and the median relMSE at a {SPECIALIZE_BUDGET:g} s budget "
             f"(against a {ref_spp}-spp `path` reference; holes filled, no other "
             "reconstruction). A switch's gain is the time (or relMSE) without it over "
             "the time with every switch; the kernel is the render's largest, in IR "
             "operations.", "",
             "| scene | policy | switches | kernel | median time (s) | gain in time | "
             f"median relMSE at {SPECIALIZE_BUDGET:g} s | gain in relMSE |",
             "|---|---|---|---|---|---|---|---|"]
    for scene, policy in SPECIALIZE_CASES:
        every = timebound.render(timebound.load(_scene_path(scene)), spp=2,
                                 policy=policy).report.specializations
        sets = {"all: " + ", ".join(every): True,
                **{f"all but {name}": [s for s in every if s != name] for name in every},
                "none": False}
        runs = {label: {"times": [], "relmse": [], "kernel": 0} for label in sets}
        for r in range(rounds):
            progress(f"specialize: {scene}, {policy}, round {r + 1}/{rounds}")
            for label, allow in sets.items():
                cmd = [sys.executable, "-m", "timebound.bench", "_specialize", "--scene", scene,
                       "--policy", policy, "--allow", json.dumps(allow or False),
                       "--reps", str(reps), "--ref-spp", str(ref_spp)]
                out = subprocess.run(cmd, check=True, capture_output=True, text=True, cwd=ROOT)
                run = json.loads(out.stdout.strip().splitlines()[-1])
                for key in ("times", "relmse"):
                    runs[label][key] += run[key]
                runs[label]["kernel"] = run["kernel"]
        base = {key: np.median(next(iter(runs.values()))[key]) for key in ("times", "relmse")}
        for label, run in runs.items():
            t, e = np.median(run["times"]), np.median(run["relmse"])
            gain = "" if label.startswith("all:") else f"{t / base['times']:.2f}"
            error_gain = "" if label.startswith("all:") else f"{e / base['relmse']:.2f}"
            lines.append(f"| {scene} | {policy} | {label} | {run['kernel']} | {t:.3f} | {gain} "
                         f"| {e:.4f} | {error_gain} |")
    return "\n".join(lines)


#: Scene files of the classic renderers whose loading is timed (beside the
#: repository, as in its tests).
LOAD_FILES = ("spd/balls-std.nff", "spd/teapot-std.nff", "spd/gears-std.nff",
              "spd/rings-std.nff", "spd/tree-std.nff", "tachyon/balls.dat", "tachyon/teapot.dat",
              "tachyon/sc98.dat", "tachyon/goblet.ac")


def load(rounds: int, reps: int, progress=print) -> str:
    """Time reading the classic renderers' files: the reader (parse,
    geometry in numpy, the BSDF objects) and Mitsuba's scene build (shapes
    and the BVH), separately; medians over repeated loads in one process."""
    import warnings

    from timebound.scenes import load_scene, to_dict_with_info

    shared = ROOT.parent / "shared" / "scenes"
    lines = ["Reading a file (parse, geometry, materials) and building Mitsuba's scene "
             "from the dict (shapes, BVH; `timebound.load` less the reader), medians of "
             f"{max(3, rounds * reps)} loads in one process after one untimed load.", "",
             "| file | triangles | spheres | reader (ms) | Mitsuba scene (ms) | total (ms) |",
             "|---|---|---|---|---|---|"]
    for name in LOAD_FILES:
        path = shared / name
        if not path.exists():
            lines.append(f"| {name} | not found in {shared} | | | | |")
            continue
        progress(f"load: {name}")
        read, build = [], []
        for i in range(1 + max(3, rounds * reps)):
            with warnings.catch_warnings():
                warnings.simplefilter("ignore")
                t0 = time.perf_counter()
                _, info = to_dict_with_info(path)
                t1 = time.perf_counter()
                load_scene(path)       # what timebound.load does: reader and build
                t2 = time.perf_counter()
            if i:
                read.append(t1 - t0)
                build.append(t2 - t1 - (t1 - t0))
        spheres = getattr(info, "spheres", info.counts.get("s", 0))
        r, b = 1e3 * float(np.median(read)), 1e3 * float(np.median(build))
        lines.append(f"| {name} | {info.triangles} | {spheres} | {r:.0f} | {b:.0f} | "
                     f"{r + b:.0f} |")
    return "\n".join(lines)


def write_section(name: str, body: str, command: str) -> None:
    """Replace the section ``name`` of BENCHMARKS.md (between markers)."""
    text = BENCHMARKS_MD.read_text() if BENCHMARKS_MD.exists() else "# Benchmarks\n"
    block = (f"<!-- {name} -->\nMeasured by `{command}` on {time.strftime('%Y-%m-%d')}; "
             f"machine: {machine()}.\n\n{body}\n<!-- /{name} -->")
    pattern = re.compile(rf"<!-- {re.escape(name)} -->.*?<!-- /{re.escape(name)} -->", re.S)
    text = pattern.sub(lambda _: block, text) if pattern.search(text) else \
        text.rstrip() + f"\n\n{block}\n"
    BENCHMARKS_MD.write_text(text)


STUDIES = {"equal-spp": equal_spp, "profile": profile, "specialize": specialize,
           "selection": selection, "load": load, "accumulation": accumulation.study,
           "stress": stress.study,
           "deadline": deadline, "error": error, "hole-filling": fill_study.study,
           "filter-levels": levels_study.study, "adaptive": adaptive_study.study,
           "wave-cost": wave_cost_study.study, "lights": lights_study.study}


#: The processes a study starts (one method or scene each): worker and its arguments.
WORKERS = {
    "_worker": (worker, (("--method", str), ("--options", str), ("--scene", str),
                         ("--spp", int), ("--max-depth", int), ("--reps", int))),
    "_deadline": (deadline_worker, (("--scene", str), ("--reps", int))),
    "_specialize": (specialize_worker, (("--scene", str), ("--policy", str), ("--allow", str),
                                        ("--reps", int), ("--ref-spp", int))),
    "_error": (error_worker, (("--method", str), ("--seeds", int), ("--ref-spp", int))),
    "_profile": (profile_worker, (("--scene", str), ("--spp", int), ("--max-depth", int))),
    "_wave_cost": (wave_cost_study.worker, (("--scene", str), ("--loading", str),
                                            ("--alive", str), ("--waves", str))),
}


#: Progress steps of each study (calls of its ``progress``), by rounds.
STEPS = {"equal-spp": lambda rounds: rounds * len(EQUAL_SPP_METHODS),
         "profile": lambda rounds: 1,
         "specialize": lambda rounds: rounds * len(SPECIALIZE_CASES),
         "selection": lambda rounds: 1,
         "load": lambda rounds: len(LOAD_FILES),
         "accumulation": lambda rounds: len(accumulation.RATIOS),
         "stress": lambda rounds: len(stress.CASES),
         "deadline": lambda rounds: rounds * 2 * len(DEADLINE_SCENES),
         "error": lambda rounds: len(ERROR_METHODS),
         "hole-filling": lambda rounds: len(fill_study.cells()),
         "filter-levels": lambda rounds: len(levels_study.cells()),
         "adaptive": lambda rounds: len(adaptive_study.SCENES),
         "lights": lambda rounds: len(lights_study.scenes()),
         "wave-cost": lambda rounds: rounds * len(wave_cost_study.cases())}
#: ``--full``: the real study (rounds, reps); the defaults take minutes.
FULL = (5, 5)


def _progress_bar(study: str, rounds: int):
    """A progress callback for a study: a bar with the step's message."""
    from tqdm import tqdm
    bar = tqdm(total=STEPS[study](rounds), desc=study, file=sys.stderr, unit="step",
               bar_format="{n}/{total} {bar:20} [{elapsed}<{remaining}] {desc}")

    def step(message: str) -> None:
        bar.set_description_str(message, refresh=False)
        bar.update()
    return step, bar.close


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="timebound bench")
    sub = parser.add_subparsers(dest="study")
    for name in STUDIES:
        p = sub.add_parser(name)
        p.add_argument("--rounds", type=int, default=3)
        p.add_argument("--reps", type=int, default=2)
        p.add_argument("--full", action="store_true",
                       help=f"the real study: --rounds {FULL[0]} --reps {FULL[1]}")
        p.add_argument("--no-write", action="store_true", help="print, do not update BENCHMARKS.md")
    for name, (_, arguments) in WORKERS.items():
        w = sub.add_parser(name)
        for flag, kind in arguments:
            w.add_argument(flag, type=kind, required=True)
    args = parser.parse_args(argv)
    if args.study in WORKERS:
        WORKERS[args.study][0](args)
        return 0
    studies = [args.study] if args.study else list(STUDIES)
    for study in studies:
        rounds, reps = FULL if getattr(args, "full", False) else (
            getattr(args, "rounds", 3), getattr(args, "reps", 2))
        step, close = _progress_bar(study, rounds)
        try:
            body = STUDIES[study](rounds=rounds, reps=reps, progress=step)
        finally:
            close()
        print(body)
        if not getattr(args, "no_write", False):
            write_section(study, body, f"timebound bench {study} --rounds {rounds} --reps {reps}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
