"""Benchmarks, run as ``timebound bench STUDY`` (``make bench`` runs them all).

Every figure is measured side by side in one run on one machine: each
method runs in a process of its own (so that peak memory is its own),
methods alternate round after round (so that a slow spell of the machine
hits them alike), and the tables give medians over all timed runs.

Studies:
* ``equal-spp``: a complete render at equal spp, timebound against Mitsuba's
  ``path``: time and peak memory.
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

ROOT = Path(__file__).resolve().parents[1]
BENCHMARKS_MD = ROOT / "BENCHMARKS.md"

EQUAL_SPP_METHODS = {
    "path": {},
    "timebound": {},
    "timebound-immediate": {"shadows": "immediate"},
}


def _rss_mib() -> float:
    with open("/proc/self/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024
    return float("nan")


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


def write_section(name: str, body: str, command: str) -> None:
    """Replace the section ``name`` of BENCHMARKS.md (between markers)."""
    text = BENCHMARKS_MD.read_text() if BENCHMARKS_MD.exists() else "# Benchmarks\n"
    block = (f"<!-- {name} -->\nMeasured by `{command}` on {time.strftime('%Y-%m-%d')}; "
             f"machine: {machine()}.\n\n{body}\n<!-- /{name} -->")
    pattern = re.compile(rf"<!-- {re.escape(name)} -->.*?<!-- /{re.escape(name)} -->", re.S)
    text = pattern.sub(lambda _: block, text) if pattern.search(text) else \
        text.rstrip() + f"\n\n{block}\n"
    BENCHMARKS_MD.write_text(text)


STUDIES = {"equal-spp": equal_spp}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="timebound bench")
    sub = parser.add_subparsers(dest="study")
    w = sub.add_parser("_worker")
    for name, kind in (("--method", str), ("--options", str), ("--scene", str),
                       ("--spp", int), ("--max-depth", int), ("--reps", int)):
        w.add_argument(name, type=kind, required=True)
    for name in STUDIES:
        p = sub.add_parser(name)
        p.add_argument("--rounds", type=int, default=3)
        p.add_argument("--reps", type=int, default=2)
        p.add_argument("--no-write", action="store_true", help="print, do not update BENCHMARKS.md")
    args = parser.parse_args(argv)
    if args.study == "_worker":
        worker(args)
        return 0
    studies = [args.study] if args.study else list(STUDIES)
    for study in studies:
        rounds = getattr(args, "rounds", 3)
        reps = getattr(args, "reps", 2)
        body = STUDIES[study](rounds=rounds, reps=reps,
                              progress=lambda m: print(m, file=sys.stderr))
        print(body)
        if not getattr(args, "no_write", False):
            write_section(study, body, f"timebound bench {study} --rounds {rounds} --reps {reps}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
