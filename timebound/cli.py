"""Command line: ``timebound render``, ``timebound demo``, ``timebound bench``."""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from .options import LIGHT_SAMPLING, SPLATS


def _progress_bar(enabled: bool):
    if not enabled:
        return None, lambda: None
    from tqdm import tqdm
    bar = tqdm(total=1000, unit="‰", leave=False, file=sys.stderr,
               bar_format="{l_bar}{bar}| {elapsed}")

    def update(fraction):
        bar.n = int(1000 * fraction)
        bar.refresh()
    return update, bar.close


def _add_render_options(p: argparse.ArgumentParser) -> None:
    p.add_argument("--budget", type=float, default=None,
                   help="seconds from the start of the render to its return (default: none)")
    p.add_argument("--spp", type=int, default=None,
                   help="most samples per pixel to plan (default: the scene's sampler)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--policy", default=None,
                   help="paths (default), weight, scanline, random, zorder, object, deadline, "
                        "adaptive")
    p.add_argument("--shadows", default=None, choices=["deferred", "immediate"])
    p.add_argument("--max-depth", type=int, default=None)
    p.add_argument("--reconstruct", default=None,
                   choices=["auto", "none", "fill", "blur", "filter", "oidn"],
                   help="how the samples become the image (default: auto)")
    p.add_argument("--style", default=None, choices=["path", "whitted"],
                   help="path (default: what Mitsuba's path converges to) or whitted "
                        "(the classic look of Tachyon and the SPD renderers)")
    p.add_argument("--split-delta", action="store_true", default=None,
                   help="trace both the mirror and the transmitted child at a hit")
    p.add_argument("--cutoff", type=float, default=None,
                   help="end paths whose throughput falls below this (biased; default 0: off)")
    p.add_argument("--threads", type=int, default=None,
                   help="Dr.Jit threads (default: the cores other processes leave free)")
    p.add_argument("--splats", default=None, choices=list(SPLATS),
                   help="how waves of whole paths add to the film (default: auto)")
    p.add_argument("--light-sampling", default=None, choices=list(LIGHT_SAMPLING),
                   help="how a vertex chooses the emitter it samples (default: measured)")
    p.add_argument("--warmup", action="store_true",
                   help="compile the kernels before the clock starts")


def _render_kwargs(args) -> dict:
    kwargs = {"budget": args.budget, "spp": args.spp, "seed": args.seed}
    for name in ("policy", "shadows", "max_depth", "reconstruct", "style", "split_delta",
                 "cutoff", "threads", "splats", "light_sampling"):
        value = getattr(args, name)
        if value is not None:
            kwargs[name] = value
    return kwargs


def cmd_render(args) -> int:
    import timebound
    scene, info = timebound.api.load_with_info(args.scene)
    kwargs = _render_kwargs(args)
    if kwargs.get("style") == "whitted" and getattr(info, "background", None) is not None:
        kwargs["background"] = tuple(info.background)   # the file's BACKGROUND
    if args.warmup:
        timebound.warmup(scene, **{k: v for k, v in kwargs.items() if k not in ("budget", "spp", "seed")})
    update, close = _progress_bar(not args.quiet and sys.stderr.isatty())
    try:
        result = timebound.render(scene, progress=update, **kwargs)
    finally:
        close()
    out = Path(args.output)
    out.parent.mkdir(parents=True, exist_ok=True)
    result.save(out)
    if args.report:
        Path(args.report).write_text(result.report.to_json())
    print(f"{out}: {result.report.summary()}")
    return 130 if result.report.interrupted else 0


def cmd_convert(args) -> int:
    from .scenes.mitsuba_xml import convert
    out = convert(args.scene, args.output, portable=not args.classic)
    print(f"{out}: written (render it with mi.load_file"
          f"{'; needs import timebound for the classic BSDF' if args.classic else ''})")
    return 0


def cmd_demo(args) -> int:
    from .demo import run_demo
    return run_demo(Path(args.output), budget=args.budget)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="timebound", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True)

    p = sub.add_parser("render", help="render a scene under a deadline")
    p.add_argument("scene", help="scene file (Mitsuba .xml, .nff, .dat or .ac)")
    p.add_argument("-o", "--output", default="out.exr", help="image file: .exr or .png")
    p.add_argument("--report", default=None, help="write the render report as JSON here")
    p.add_argument("-q", "--quiet", action="store_true", help="no progress bar")
    _add_render_options(p)
    p.set_defaults(run=cmd_render)

    p = sub.add_parser("convert", help="write a scene file of another renderer (.nff, .dat, "
                                       ".ac) as Mitsuba XML, meshes as PLY beside it")
    p.add_argument("scene", help="scene file: .nff, .dat or .ac")
    p.add_argument("output", help="the Mitsuba XML file to write")
    p.add_argument("--classic", action="store_true",
                   help="keep the classic BSDF (highlights, ambient; rendering the file then "
                        "needs import timebound) instead of Mitsuba's own plugins")
    p.set_defaults(run=cmd_convert)

    p = sub.add_parser("demo", help="render a shipped scene under a deadline and compare "
                                    "with Mitsuba's path at equal time")
    p.add_argument("-o", "--output", default="out/demo", help="folder for images and report")
    p.add_argument("--budget", type=float, default=0.5)
    p.set_defaults(run=cmd_demo)

    sub.add_parser("bench", help="benchmarks (timebound bench --help)", add_help=False)

    argv = sys.argv[1:] if argv is None else argv
    if argv[:1] == ["bench"]:
        from .bench import main as bench_main
        return bench_main(argv[1:])
    args = parser.parse_args(argv)
    try:
        return args.run(args)
    except (ValueError, FileNotFoundError, TypeError) as error:
        print(f"timebound: error: {error}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    sys.exit(main())
