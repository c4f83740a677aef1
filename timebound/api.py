"""The Python API: load a scene, render it under a deadline, warm it up."""

from __future__ import annotations

import math
import os
import re
import time
from dataclasses import dataclass, field
from pathlib import Path

import mitsuba as mi
import numpy as np

from . import classic
from .options import RenderOptions
from .policies import resolve_policy
from . import blur, gain, identity, planner, reconstruct
from .film import warm_up as film_warm_up
from .report import Report
from .scheduler import render_scene


@dataclass
class Result:
    """A render: the developed film and what it took."""

    tensor: mi.TensorXf
    report: Report
    #: H x W bool: the pixels that got sample weight (the others were filled).
    coverage: np.ndarray | None = None
    #: (render time in seconds, H x W x 3 image) pairs asked for by ``timeline``.
    timeline: list = field(default_factory=list)
    #: The developed film before reconstruction (H x W x C, float32): what
    #: was traced, untraced pixels 0. The same as the image with
    #: ``reconstruct='none'``.
    raw: np.ndarray | None = None
    #: The per-pixel sums a guided reconstruction or the policy recorded
    #: (read through :attr:`features`, after the render's clock).
    stats: object = None

    @property
    def features(self):
        """Per-pixel albedo, normal, distance and sample statistics of the
        camera rays (:class:`timebound.integrators.features.PixelArrays`),
        where a guided reconstruction or the policy recorded them; else None."""
        if self.stats is None:
            return None
        if not hasattr(self, "_features"):
            self._features = self.stats.arrays()
        return self._features

    @property
    def image(self) -> np.ndarray:
        """Linear RGB, H x W x 3, float32."""
        return np.array(self.tensor, dtype=np.float32)[..., :3]

    def save(self, path) -> None:
        """Write the image: ``.exr`` keeps linear floats, ``.png`` is sRGB 8-bit."""
        save_image(self.image, path)


def save_image(image: np.ndarray, path) -> None:
    path = str(path)
    bitmap = mi.Bitmap(np.ascontiguousarray(image, dtype=np.float32),
                       pixel_format=mi.Bitmap.PixelFormat.RGB)
    if path.lower().endswith((".png", ".jpg", ".jpeg")):
        bitmap = bitmap.convert(mi.Bitmap.PixelFormat.RGB, mi.Struct.Type.UInt8, srgb_gamma=True)
    elif not path.lower().endswith(".exr"):
        raise ValueError(f"{path}: expected an .exr, .png or .jpg file name")
    bitmap.write(path)


def load(scene) -> mi.Scene:
    """An ``mi.Scene`` from a Mitsuba XML file, another renderer's scene file
    (``.nff``, ``.dat``, ``.ac``; see :mod:`timebound.scenes`), a scene dict, or a scene."""
    return load_with_info(scene)[0]


def load_with_info(scene):
    """``(mi.Scene, info)``: :func:`load`, and for another renderer's file
    what its reader learnt that the scene cannot hold (background, ray
    depth; :func:`timebound.scenes.to_dict_with_info`), else None."""
    if isinstance(scene, mi.Scene):
        return scene, None
    if isinstance(scene, dict):
        return _unwrap_option_errors(mi.load_dict, scene), None
    if isinstance(scene, (str, os.PathLike)):
        loaded, info = _load_file(Path(scene))
        # The scene is ours: its classic materials can share one BSDF per kind.
        classic.share_materials(loaded)
        return loaded, info
    raise TypeError(f"expected an mi.Scene, a scene dict or a file path, got "
                    f"{type(scene).__name__}")


def _load_file(path: Path):
    if not path.exists():
        raise FileNotFoundError(f"{path}: no such scene file")
    if path.suffix.lower() == ".xml":
        return _unwrap_option_errors(mi.load_file, str(path)), None
    from .scenes import READERS, load_scene
    if path.suffix.lower() in READERS:
        # Files of other renderers name no integrator: Mitsuba's path,
        # with the file's ray depth where it has one, renders them with
        # mi.render, and timebound.render takes its max_depth.
        return load_scene(path)
    raise ValueError(f"{path}: unsupported scene format {path.suffix!r} (expected .xml "
                     f"or {', '.join(sorted(READERS))})")


def _unwrap_option_errors(loader, source):
    """Mitsuba's loader wraps the plugin's ValueError (a bad property) in a
    RuntimeError with a traceback; give the user the ValueError itself."""
    try:
        return loader(source)
    except RuntimeError as error:
        message = str(error)
        marker = "ValueError: "
        if marker in message:
            detail = message[message.rindex(marker) + len(marker):].strip()
            where = f"{source}: " if isinstance(source, str) else ""
            raise ValueError(f"{where}integrator 'timebound': {detail}") from None
        raise


def scene_options(scene: mi.Scene) -> dict:
    """The estimator options a scene's own integrator asks for: a
    ``timebound`` integrator's options, or ``max_depth``/``rr_depth`` of a
    ``path`` integrator, so that both render the same light transport."""
    from .integrators import TimeboundIntegrator
    integrator = scene.integrator()
    if isinstance(integrator, TimeboundIntegrator):
        o = integrator.options
        return {name: getattr(o, name) for name in RenderOptions.names()
                if name not in ("spp", "seed")}
    text = str(integrator) if integrator is not None else ""
    found = {}
    for name in ("max_depth", "rr_depth"):
        match = re.search(rf"{name}\s*=\s*(-?\d+)", text)
        if match:
            value = int(match.group(1))
            found[name] = -1 if value >= 0xFFFFFFFF else value
    return found


def render(scene, budget: float | None = None, spp: int | None = None, seed: int = 0,
           sensor: int = 0, progress=None, timeline=(), **options) -> Result:
    """Render ``scene`` and return its best image by the deadline.

    ``budget``: wall-clock seconds from this call to its return, not counting
    the loading of a scene given as a file or dict, nor the Dr.Jit work
    queued before the call, which is finished first (``report.queued_wait``;
    ``None``: trace all ``spp`` samples). ``spp``: the most samples per
    pixel to plan (default: the scene's sampler). Further options: ``max_depth``, ``rr_depth``,
    ``hide_emitters``, ``shadows``, ``policy``, ``wave_size``,
    ``pool_capacity`` (see :class:`timebound.RenderOptions`); where not given,
    the scene's own integrator settings apply. ``progress``: called after
    each wave with the fraction done. ``timeline``: render times (seconds) at
    which to keep the image the render would return if stopped there
    (``Result.timeline``; the snapshots' own cost is kept off the clock).
    """
    scene = load(scene)
    start = time.perf_counter()
    unknown = set(options) - set(RenderOptions.names())
    if unknown:
        raise TypeError(f"render(): unknown option(s) {', '.join(sorted(unknown))}; "
                        f"accepted: {', '.join(RenderOptions.names())}")
    for t in timeline:
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not 0 <= t < math.inf:
            raise ValueError(f"timeline: expected render times in seconds >= 0, got {t!r}")
    chosen = {**scene_options(scene), **options, "budget": budget, "spp": spp, "seed": seed}
    opts = RenderOptions(**chosen)
    sensors = scene.sensors()
    if not sensors:
        raise ValueError("render(): the scene has no sensor")
    output = render_scene(scene, sensors[sensor], opts, start=start, progress=progress,
                          timeline=tuple(timeline))
    return Result(tensor=output.tensor, report=output.report, coverage=output.coverage,
                  timeline=output.timeline, raw=output.raw, stats=output.features)


def _thinned(covered: np.ndarray, keep_one_in: int = 2) -> np.ndarray:
    """Sample weights of a film's traced pixels (``covered``), one pixel in
    ``keep_one_in`` kept in raster order: a film with holes, to time a
    reconstruction on."""
    weights = np.zeros(covered.shape, np.float32)
    weights.reshape(-1)[::keep_one_in] = covered.reshape(-1)[::keep_one_in]
    return weights


def warmup(scene, **options) -> Report:
    """Compile the kernels a render of ``scene`` with these options will use,
    fault in the pool's memory and calibrate the cost model, so that the next
    render is warm; for ``auto`` also measure what the filter and the blur
    gain on the scene (:mod:`timebound.gain`); its renders without a
    deadline measure the emitters' shares (``light_sampling``). Takes a few renders' time,
    on 2 cores with kernels cached: 2.0-2.6 s for the 128x128 Cornell box,
    ``env-lit.xml`` and ``two-spheres.xml``, 6-8 s for the 512x512
    ``teapot.nff`` and ``sc98.dat``."""
    scene = load(scene)
    key = identity.scene_key(scene)
    options = {k: v for k, v in options.items() if k not in ("budget", "spp")}
    capacity = options.get("pool_capacity", RenderOptions().pool_capacity)
    film = scene.sensors()[0].film()
    pixels = int(film.crop_size()[0]) * int(film.crop_size()[1])
    # (two samples at least: pixels that see only the background take one,
    # which is another kernel where the policy looks pixels up by rank)
    spp = max(2, -(-capacity // pixels))
    # Full in-place waves and the subset waves of the tail, then waves
    # chosen by the policy's priority; these compile and fault in memory, so
    # the cost model starts afresh for two renders under deadlines, whose
    # waves (full, shrinking and draining) calibrate it.
    developed = render(scene, spp=spp, **options).raw
    render(scene, spp=spp, **{**options, "wave_size": max(1, capacity // 8)})
    # The guided reconstructions that ``auto`` may choose under a deadline:
    # their kernels (and those of waves that record features), and OIDN's
    # device, whose creation is a first call's cost only.
    # A second, warm render of each measures its cost at this film's size.
    if options.get("reconstruct", "auto") == "auto":
        for method in ("filter", "oidn"):
            if method == "filter" or reconstruct.oidn_available():
                render(scene, spp=spp, **{**options, "reconstruct": method})
                render(scene, spp=2, **{**options, "reconstruct": method})
        # What the filter gains on this scene, which auto weighs it by.
        gain.measure(scene, **options)
    if options.get("reconstruct", "auto") in ("auto", "filter"):
        reconstruct.compile_hole_filling()
    if options.get("reconstruct", "auto") != "none":
        film_warm_up(*developed.shape)
    # A budget too small for any wave develops an empty film: kernels of
    # their own (a film no wave wrote), 10 ms to compile on a 512x512 image.
    render(scene, spp=spp, budget=1e-4, **options)
    planner.forget(key)
    shadows = options.get("shadows", RenderOptions().shadows)

    def half_pass(waves: str, *steps: str) -> float:
        """A budget for half a pass of ``waves`` beside the reserved time
        of ``steps`` (and of the finish): on a film whose pass takes longer
        than those steps, it leaves holes to fill (unless the film's filter
        spreads each sample over its neighbours)."""
        return (planner.cost(key, waves, pixels).upper(pixels // 2)
                + sum(planner.cost(key, kind, pixels).reserve(pixels)
                      for kind in steps + ("finish-" + shadows,)))
    if options.get("reconstruct", "auto") in ("auto", "fill"):
        # auto's short budgets trace waves that record no features (their
        # holes only filled), which the guided renders below do not
        # calibrate. Then half a pass teaches the fill's model: a prior too
        # low would keep the fill from ever running, refused at the end of
        # every short render, so from ever being measured. Where this
        # render did not fill (a wave ran late, or a small film's pass fit),
        # the fill is timed here, on the film it left (or, where it traced
        # nothing, on a pass) with every other pixel dropped (its time
        # hardly depends on the share traced).
        for budget in (0.05, 0.02):
            render(scene, spp=spp, budget=budget, **{**options, "reconstruct": "fill"})
        half = render(scene, spp=spp, budget=half_pass("paths", "fill"),
                      **{**options, "reconstruct": "fill"})
        fill = planner.cost(key, "fill", pixels)
        if not fill.samples:
            # (a film without samples fills nothing: where that render
            # traced none, a pass does)
            film = (half if half.coverage.any() else
                    render(scene, spp=1, **{**options, "reconstruct": "none"}))
            weights = _thinned(film.coverage)
            for _ in range(2):
                t = time.perf_counter()
                reconstruct.reconstruct("fill", film.raw, weights, None)
                fill.update(pixels, time.perf_counter() - t)
    if options.get("reconstruct", "auto") in ("auto", "blur"):
        # The blur's two models (:func:`timebound.blur.cost_kind`), timed
        # here on films of the samples a pixel it is planned for: a pass,
        # and a half, a quarter and a tenth of one (pixels dropped in
        # raster order; the blur on a level of the pyramid). (Taught by
        # renders of many samples, on the film itself, it predicted 10 ms
        # at 512x512 where sparse films take 4-5; by renders of half a
        # pass, it was refused for lack of time in some and never learnt.)
        one_pass = render(scene, spp=1, **{**options, "reconstruct": "none"})
        spacing = gain.blur_spacing(key)
        for keep_one_in in (1, 2, 4, 10):
            samples_per_pixel = 1.0 / keep_one_in
            film_weights = _thinned(one_pass.coverage, keep_one_in)
            model = planner.cost(key, blur.cost_kind(samples_per_pixel, spacing), pixels)
            for timed in (False, True, True):       # (a first call may compile)
                t = time.perf_counter()
                reconstruct.reconstruct("blur", one_pass.raw, film_weights, None,
                                        samples_per_pixel=samples_per_pixel,
                                        blur_spacing=spacing)
                if timed:
                    model.update(pixels, time.perf_counter() - t)
    if options.get("reconstruct", "auto") in ("auto", "filter"):
        # A filter on a first pass cut short also fills the holes it leaves,
        # a step with a model of its own (per film size) that films with
        # every pixel sampled do not teach: its prior, taken in full, made
        # the first such filter on two-spheres.xml end 12 ms late. A budget
        # of half a pass beside the filter's reserved time teaches it.
        # Then waves of many sizes teach the model of waves that record
        # features, which auto's renders that blur never do: taught by that
        # one wave only, it predicted 570K samples of teapot.nff in 0.43 s
        # where 900K fit, and auto blurred at 0.5 s (relMSE 0.0055) where
        # the filter gives 0.0034.
        render(scene, spp=spp, budget=half_pass("paths+features", "filter", "filter-holes"),
               **{**options, "reconstruct": "filter"})
        render(scene, spp=spp, budget=0.2, **{**options, "reconstruct": "filter"})
    if options.get("splats", "auto") == "auto" and getattr(
            resolve_policy(options.get("policy", RenderOptions().policy)), "whole_paths", False):
        # Short renders may choose waves that splat with atomics: their
        # recordings, and a model measured, so that no render under a
        # deadline chooses them on a prior (and probes with small waves).
        # (Waves without features, which the blur and the fill take, first;
        # then the filter's, which record features.)
        for budget, method in ((0.05, "fill"), (0.02, "fill"), (0.05, None), (0.1, "filter")):
            render(scene, spp=spp, budget=budget, **{**options, "splats": "local",
                                                     "reconstruct": method or
                                                     options.get("reconstruct", "auto")})
    render(scene, spp=spp, budget=0.3, **options)
    render(scene, spp=spp, budget=0.1, **options)
    return render(scene, spp=spp, budget=0.05, **options).report
