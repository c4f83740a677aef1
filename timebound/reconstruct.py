"""Reconstruction: turning the few samples traced by the deadline into the
best image, inside the same budget.

At short budgets the error of a render is noise, not missing pixels, so the
raw estimate is rarely the best answer. Methods, in order of cost:
* ``none``: the raw estimate (pixels without a sample stay black);
* ``fill``: untraced pixels filled from their neighbours (pull-push, each
  traced pixel spread as if no brighter than the upper quartile of them);
  traced pixels keep their estimate: the unbiased image;
* ``blur``: a Gaussian blur as wide as the spacing of the samples
  (:mod:`timebound.blur`), which fills the holes and removes noise at
  once, and narrows as the samples accumulate: for films of a sample a
  pixel or fewer;
* ``filter``: an edge-avoiding a-trous wavelet filter (Dammertz et al. 2010,
  with the variance-guided luminance weight of Schied et al.'s SVGF), in
  Dr.Jit, guided by the camera rays' albedo, normal and distance, its
  strength set by each pixel's estimated variance (so that it fades out as
  the samples converge);
* ``oidn``: Intel Open Image Denoise (``pyoidn``, CPU, HDR, with albedo and
  normal), on the box-filtered estimate, then the film's own filter;
  both guided methods keep each pixel with many samples within a few
  standard errors of its estimate (:func:`within_reach`);
* ``auto``: under a deadline, :func:`plan` picks before the first wave the
  method whose cost fits the budget, and :func:`finish` checks the result
  against the noise estimated from the per-pixel variance, falling back to a
  cheaper method or to the unbiased estimate; without a deadline, ``fill``.

Each method's cost is modelled per pixel like a wave's, so that the
scheduler reserves the time it needs before the deadline.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field

import drjit as dr
import mitsuba as mi
import numpy as np

from . import blur
from .film import pack4, pull_push

METHODS = ("auto", "none", "fill", "blur", "filter", "oidn")
#: Methods that read the per-pixel features and moments.
GUIDED = ("filter", "oidn")
#: ``auto`` plans OIDN only when its predicted cost is at most this share of
#: the budget, and the filter when its cost is at most FILTER_SHARE: the rest
#: is for rays. (At 30%, the filter was refused where it paid most: on
#: the 128x128 Cornell box at 20 ms it costs 5-6 ms and gives a fifth of the
#: error of the samples that time would trace instead. At 50% it was
#: refused on the 512x512 teapot.nff and sc98.dat at 0.1 s while it took
#: 54 and 57 ms; with its check in Dr.Jit it takes 35-57 ms there, holes
#: filled, and is planned. 60% was tried only together with the first
#: capped fill, whose unwarmed first call broke the deadline at 20 ms.)
OIDN_SHARE = 0.3
FILTER_SHARE = 0.5
#: ... and OIDN only when the rest of the budget is predicted to trace this
#: many samples a pixel (on sparser input it paints blotches), the filter
#: only when it is predicted to trace FILTER_MIN_SPP (on sparser films its
#: gain is lost: see filter_gain); the margin covers waves that trace less
#: than predicted.
OIDN_MIN_SPP = 2
FILTER_MIN_SPP = 0.25
#: Where OIDN's share of the error was measured on the scene (and so is
#: weighed against the other methods' by the samples each leaves), it may
#: take up to this share of the budget, where the rest is predicted to
#: trace one sample a pixel, the least its share was measured at. (Capped
#: at FILTER_SHARE, it was refused at 0.5 s on the 512x512 ``teapot.nff``
#: and ``sc98.dat``, 0.29-0.36 s each, where ``oidn`` scored 0.0018 and
#: 0.011 against ``auto``'s 0.0055 and 0.036.)
OIDN_WEIGHED_SHARE = 0.7
OIDN_WEIGHED_MIN_SPP = 1
#: The relMSE the filter leaves with 1 to LEVELS levels, over that of
#: filling the holes only from the same samples: the largest ratio of each
#: in ``timebound bench filter-levels`` on films of FILTER_FULL_SPP samples
#: a pixel or more (0.5-1.7 on four scenes; on ``sc98.dat`` more than two
#: levels blur more than they remove). ``auto`` plans the filter only where
#: the samples its time leaves, divided by its gain (:func:`filter_gain`),
#: are more than fill's: the raw error falls as one over the samples, so
#: the filter must remove more error than the samples it costs would have.
FILTER_GAIN = (0.58, 0.44, 0.38, 0.39, 0.43)
#: Below this many samples a pixel the filter's gain fades (most pixels
#: are holes, which it fills and does not filter): on the films of
#: filter-levels from 0.07 to 0.46 samples a pixel, five levels left 0.15
#: to 0.84 of fill's error. On ``two-spheres.xml`` at 50 ms, the filter
#: after 0.3 samples a pixel scored 0.088, the raw estimate of 1.2 samples
#: 0.049.
FILTER_FULL_SPP = 0.5
#: Where the gain was measured on the scene (:mod:`timebound.gain`, at
#: warm-up, on films of one sample a pixel), ``auto`` expects this many
#: times it from FILTER_FULL_SPP, and never below GAIN_FLOOR: films of half
#: a sample to one hold holes, which the filter fills and does not filter
#: (``teapot.nff`` at 0.58 samples a pixel: 0.14 of fill's error, 0.066 at
#: one, for five levels). Measured at one sample a pixel, the gain at
#: five levels was within 10% of the one against the reference on four
#: scenes (at one and two levels on the Cornell box, 16% and 28% below
#: it); on ``sc98.dat`` it was 0.24 where the reference says 0.37.
GAIN_MARGIN = 1.5
GAIN_FLOOR = 0.03
#: ``auto`` skips a guided method when the raw image's estimated relMSE is
#: below this: the noise left is smaller than the bias a filter adds.
NOISE_FLOOR = 2e-4
#: ``auto`` refuses a result that moved the image (see relative_change) by
#: more than this many times the estimated noise of the raw image.
MAX_CHANGE = 1.8
#: Albedo below this is not divided out (it would amplify the noise).
MIN_ALBEDO = 0.02
#: ``auto`` plans the blur only on scenes where warm-up measured it
#: (:func:`timebound.gain.calibrate_blur`, at a quarter of a sample a pixel
#: and at one), and only where the budget is predicted to trace at most
#: this many samples a pixel: beyond, its share was not measured, and the
#: guided methods know the noise of each pixel, which the blur does not.
BLUR_MAX_SPP = 2.0
#: Where the last wave ran late and the blur, or the fill of the holes, no
#: longer fits the time left, it still runs if it is predicted to end at
#: most this long after the deadline: what the render returns without it
#: costs far more than a little time (holes left black: at 20 ms on
#: ``teapot.nff``, relMSE 0.39 against 0.03-0.05 blurred; the raw estimate
#: of a film with weight in every pixel: on ``two-spheres.xml``, 0.061-0.121
#: against 0.023-0.025 blurred), and the deadline's target allows a p99 of
#: 5 ms at short budgets.
LATE_GRACE = 2e-3


@dataclass
class Reconstruction:
    """What reconstruction did: the method, why, its seconds, the relMSE the
    raw image's noise was estimated to have, whether it was a first,
    compiling call (whose time says nothing of later ones), and the time of
    each method that ran."""

    method: str
    reason: str
    seconds: float = 0.0
    estimated_relmse: float | None = None
    cold: bool = False
    #: Seconds of each method that ran whole (``auto`` may run one and keep
    #: another), of one level of the filter (``"filter-level"``) and of
    #: filling the holes it left (``"filter-holes"``), by the cost model
    #: each teaches.
    times: dict = field(default_factory=dict)
    #: Whether some pixel had no sample of its own: the filter's time then
    #: includes filling those holes, a cost that its model leaves out.
    holes: bool = False


def oidn_available() -> bool:
    try:
        import pyoidn  # noqa: F401
    except ImportError:
        return False
    return True


def plan(requested: str, budget: float | None, pixels: int, costs,
         measured_gain: tuple | None = None, measured_blur=None,
         growth=None, cores_changed: bool = False) -> tuple[str, str, int]:
    """The method a render prepares for, why, and the filter's levels.
    ``costs(kind)`` gives the cost model of a method (seconds against
    pixels) or of a wave of whole paths (seconds against camera samples);
    ``measured_gain``: the filter's gain measured on the scene, per number
    of levels (:func:`timebound.gain.measured`); ``measured_blur``: the
    blur's (:func:`timebound.gain.measured_blur`); ``growth``: each one's
    measured at more samples (:func:`timebound.gain.measured_growth`).
    Where the whole filter does not fit, ``auto`` plans the most levels of
    it that do (each lowers the error: see LEVELS), and where the gain was
    measured on the scene, the levels of the least expected error (on
    ``sc98.dat`` two levels leave less than five); the blur, where its
    expected error is lower than the filter's or fill's (each a share of
    fill's error from the samples its time leaves, over those samples);
    OIDN where it fits, and where its share was measured, only where its
    expected error is the lowest; never where the free cores changed
    before this render (``cores_changed``: :func:`timebound.machine.cores_changed`)."""
    if requested != "auto":
        if requested == "oidn" and not oidn_available():
            raise ValueError("reconstruct: 'oidn' needs the pyoidn package "
                             "(pip install pyoidn)")
        return requested, "asked for", LEVELS
    if budget is None:
        return "fill", "no deadline: the unbiased estimate", LEVELS
    oidn_cost = costs("oidn").reserve(pixels)

    def samples_after(guided_cost, waves="paths+features", holes="fill"):
        """Camera samples the budget traces besides a guided method (whose
        waves record features): where they would not take every pixel
        once, the planner also keeps the time to fill the holes (which the
        filter fills its own way, ``holes``)."""
        samples = costs(waves).lanes_within(budget - guided_cost)
        if samples < pixels:
            samples = costs(waves).lanes_within(budget - guided_cost
                                                - costs(holes).reserve(pixels))
        return samples
    if growth is not None and growth.noise is not None:
        # The rule of :func:`finish`, applied before the waves: a render
        # whose noise will be below it would pay for features and reserved
        # time that it then does not use (at 2 s on ``two-spheres.xml`` it
        # traced 0.85 of the samples of ``none``, and kept fill).
        samples = samples_after(0.0, waves="paths")
        noise = growth.noise * pixels / max(samples, 1)
        if noise < NOISE_FLOOR:
            return "fill", (f"predicted noise (relMSE {noise:.1e}, from {samples} samples, "
                            f"as measured on this scene) below {NOISE_FLOOR:.0e}: a filter "
                            f"would add more bias than it removes"), LEVELS
    # Weighed by its measured share, OIDN may take OIDN_WEIGHED_SHARE of
    # the budget, and its samples are those the time of the filter that
    # backs it (fallbacks) leaves too; else OIDN_SHARE, the rest for rays.
    weighed = growth is not None and growth.oidn is not None
    oidn_budget_share = OIDN_WEIGHED_SHARE if weighed else OIDN_SHARE
    oidn_min_spp = OIDN_WEIGHED_MIN_SPP if weighed else OIDN_MIN_SPP
    backup = shortened_filter(costs, LEVELS).reserve(pixels) if weighed else 0.0
    oidn_samples = samples_after(oidn_cost + backup)
    why_not = None
    if not oidn_available():
        why_not = "pyoidn is not installed"
    elif cores_changed:
        why_not = ("the free cores changed before this render: OIDN's time on them is not "
                   "known yet")
    elif oidn_cost > oidn_budget_share * budget:
        why_not = (f"OIDN's {oidn_cost * 1e3:.1f} ms did not fit {oidn_budget_share:.0%} of the "
                   f"budget")
    elif oidn_samples < oidn_min_spp * pixels:
        why_not = (f"the time left after OIDN's {oidn_cost * 1e3:.1f} ms would not trace "
                   f"{oidn_min_spp} sample{'' if oidn_min_spp == 1 else 's'} a pixel")
    elif not weighed:
        return "oidn", (f"OIDN's predicted {oidn_cost * 1e3:.1f} ms fit {OIDN_SHARE:.0%} of "
                        f"the budget, with time for {OIDN_MIN_SPP}+ samples a pixel"), LEVELS
    method, reason, levels, expected = _plan_without_oidn(budget, pixels, costs, samples_after,
                                                          measured_gain, measured_blur, growth)
    if why_not is None:
        from .gain import grown
        share = min(1.0, max(GAIN_FLOOR, GAIN_MARGIN * grown(*growth.oidn,
                                                             oidn_samples / pixels)))
        oidn_why = (f"OIDN's predicted {oidn_cost * 1e3:.1f} ms leave time for {oidn_samples} "
                    f"samples, from which it leaves up to {share:.2f} of fill's error (as "
                    f"measured on this scene)")
        if share / oidn_samples <= expected:
            return "oidn", f"{oidn_why}: less error than {method} ({reason})", LEVELS
        why_not = f"{oidn_why}: more error than {method}"
    return method, f"{reason}; {why_not}", levels


def _plan_without_oidn(budget: float, pixels: int, costs, samples_after, measured_gain,
                       measured_blur, growth) -> tuple[str, str, int, float]:
    """:func:`plan`'s choice between the filter, the blur and fill (see
    there), and its expected error: the share of fill's error it leaves,
    over the samples its time leaves."""
    fill_samples = samples_after(0.0, waves="paths")
    measured_on = " (as measured on this scene)" if measured_gain else ""

    def refusal(levels: int, filter_cost: float, samples: int) -> str | None:
        """Why the filter with ``levels`` levels is not planned (None: it is)."""
        with_levels = "with one level" if levels == 1 else f"with {levels} levels"
        if filter_cost > FILTER_SHARE * budget:
            return f"not even the filter's {filter_cost * 1e3:.1f} ms {with_levels} fit"
        if samples < FILTER_MIN_SPP * pixels:
            return (f"the time left after the filter's {filter_cost * 1e3:.1f} ms "
                    f"{with_levels} would not trace {FILTER_MIN_SPP:g} samples a pixel")
        gain = filter_gain(levels, samples / pixels, measured_gain, growth)
        if samples <= gain * fill_samples:
            return (f"the filter would cost more error than it removes: {with_levels} it "
                    f"leaves time for {samples} samples, fill for {fill_samples}, and "
                    f"{with_levels} it leaves up to {gain:.2f} of fill's error from the "
                    f"same samples{measured_on}")
        return None
    blurring = _blur_plan(budget, pixels, costs, measured_blur, growth)
    chosen = None
    for levels in range(LEVELS, 0, -1):
        filter_cost = shortened_filter(costs, levels).reserve(pixels)
        samples = samples_after(filter_cost, holes="filter-holes")
        why = refusal(levels, filter_cost, samples)
        if why is None:
            gain = filter_gain(levels, samples / pixels, measured_gain, growth)
            if chosen is None or gain / samples < chosen[1] / chosen[2]:
                chosen = (levels, gain, samples, filter_cost)
            if not measured_gain:
                break
    if chosen is not None:
        levels, gain, samples, filter_cost = chosen
        if blurring is not None and blurring.share / blurring.samples < gain / samples:
            return ("blur", blurring.why(f"the filter {gain:.2f} of it from {samples}"),
                    LEVELS, blurring.share / blurring.samples)
        of_levels = "" if levels == LEVELS else f" with {levels} of {LEVELS} levels"
        return "filter", (f"the filter's predicted {filter_cost * 1e3:.1f} ms{of_levels} fit "
                          f"{FILTER_SHARE:.0%} of the budget, for up to {gain:.2f} of "
                          f"fill's error from {samples} samples{measured_on}"), levels, \
            gain / samples
    if blurring is not None and blurring.share / blurring.samples < 1.0 / max(fill_samples, 1):
        return ("blur", f"{blurring.why(f'fill all of it from {fill_samples}')}; {why}", LEVELS,
                blurring.share / blurring.samples)
    # (The last level tried is the cheapest: why even that one was refused.)
    return "fill", why, LEVELS, 1.0 / max(fill_samples, 1)


@dataclass
class _BlurPlan:
    """The blur as a candidate of ``auto``: its reserved seconds, the camera
    samples the rest of the budget traces, and the share of fill's error it
    is expected to leave on them."""

    cost: float
    samples: int
    share: float

    def why(self, against: str) -> str:
        return (f"the blur's predicted {self.cost * 1e3:.1f} ms leave time for {self.samples} "
                f"samples, from which it leaves up to {self.share:.2f} of fill's error (as "
                f"measured on this scene), against {against}")


def blur_cost(budget: float, pixels: int, costs, spacing: float) -> tuple[str, float, int]:
    """The blur's cost model for a render of ``budget`` (its kind, by the
    samples a pixel the rest of the budget traces: :func:`timebound.blur.cost_kind`),
    the seconds it reserves and those samples."""
    for kind in ("blur-sparse", "blur"):
        cost = costs(kind).reserve(pixels)
        samples = costs("paths").lanes_within(budget - cost)
        if blur.cost_kind(samples / pixels, spacing) == kind:
            break
    return kind, cost, samples


def _blur_plan(budget: float, pixels: int, costs, measured, growth=None) -> _BlurPlan | None:
    """The blur, where it was measured on the scene, fits FILTER_SHARE of
    the budget and leaves at most BLUR_MAX_SPP samples a pixel (any number,
    where ``growth`` measured it at more); else None. Its share is
    GAIN_MARGIN times the one measured at the film's samples a pixel
    (:meth:`timebound.gain.BlurGain.at`, and beyond one sample a pixel
    :func:`timebound.gain.grown`)."""
    from .gain import grown
    if measured is None:
        return None
    _, cost, samples = blur_cost(budget, pixels, costs, measured.spacing)
    if cost > FILTER_SHARE * budget:
        return None
    if samples <= 0 or (growth is None and samples > BLUR_MAX_SPP * pixels):
        return None
    at = (measured.at(samples / pixels) if growth is None or samples <= pixels else
          grown(measured.at(1.0), growth.blur, samples / pixels))
    share = min(1.0, max(GAIN_FLOOR, GAIN_MARGIN * at))
    return _BlurPlan(cost, samples, share)


def filter_gain(levels: int, spp: float, measured: tuple | None = None,
                growth=None) -> float:
    """The largest share of fill's error that the filter with ``levels``
    levels is expected to leave on a film of ``spp`` camera samples a
    pixel: from FILTER_FULL_SPP, GAIN_MARGIN times the gain ``measured`` on
    the scene (:mod:`timebound.gain`; beyond one sample a pixel, grown as
    measured by ``growth``: :func:`timebound.gain.grown`), else FILTER_GAIN;
    below, nearer 1 as the film thins out, with the square of the share of
    FILTER_FULL_SPP traced (an envelope over every sparser film of
    filter-levels, which that study checks)."""
    from .gain import grown
    at = (None if not measured else measured[levels - 1] if growth is None else
          grown(measured[levels - 1], growth.filter[levels - 1], spp))
    full = (FILTER_GAIN[levels - 1] if at is None else
            min(1.0, max(GAIN_FLOOR, GAIN_MARGIN * at)))
    share = min(1.0, spp / FILTER_FULL_SPP)
    return 1.0 - (1.0 - full) * share ** 2


def shortened_filter(costs, levels: int):
    """The cost model of the filter with ``levels`` of its LEVELS levels:
    the whole filter's, less the levels left out."""
    return costs("filter").less(costs("filter-level"), LEVELS - levels)


def film_kernel(rfilter) -> np.ndarray | None:
    """The film's reconstruction filter at whole-pixel offsets, normalised
    (None for a box filter): what turns a box-filtered image into one like
    the film's."""
    if rfilter.is_box_filter():
        return None
    r = int(np.floor(rfilter.radius()))
    taps = np.array([float(np.ravel(rfilter.eval(float(k)))[0]) for k in range(-r, r + 1)])
    return (taps / taps.sum()).astype(np.float32)


def convolve(image: np.ndarray, kernel: np.ndarray | None) -> np.ndarray:
    """A separable convolution of H x W x C by ``kernel`` (edges clamped)."""
    if kernel is None:
        return image
    r = len(kernel) // 2
    for axis in (0, 1):
        pad = [(0, 0)] * image.ndim
        pad[axis] = (r, r)
        padded = np.pad(image, pad, mode="edge")
        n = image.shape[axis]
        image = sum(k * np.take(padded, np.arange(i, i + n), axis=axis)
                    for i, k in enumerate(kernel))
    return image.astype(np.float32)


def reconstruct(method: str, tensor: np.ndarray, weights: np.ndarray,
                guides: "Guides | None", kernel: np.ndarray | None = None,
                levels: int | None = None, times: dict | None = None,
                stop_at: float | None = None, samples_per_pixel: float = 1.0,
                blur_spacing: float = blur.DEFAULT_SPACING
                ) -> tuple[np.ndarray, float, int | None]:
    """Apply ``method`` to a developed film (H x W x C, C >= 3; ``weights``:
    the film's sample weight per pixel; ``kernel``: :func:`film_kernel`;
    ``levels``: the filter's, LEVELS unless given; ``stop_at``: see
    :func:`atrous`; ``samples_per_pixel``, ``blur_spacing``: the camera
    samples the film holds, and the blur's width in their spacings, for
    the blur). Channels beyond RGB are filled. Returns the image, how
    far it moved the pixels with samples (:func:`relative_change`; 0 for
    the methods ``auto`` does not check: fill, which keeps them, and the
    blur) and the filter's levels run (None
    for the other methods). The filter records the seconds of one of its
    levels in ``times``, under ``"filter-level"``."""
    covered = weights > 0
    if method == "none" or not covered.any():
        return tensor, 0.0, None
    if method == "fill":
        return pull_push(tensor, weights, capped=True), 0.0, None
    if method == "blur":
        return blur.blur(tensor, weights, samples_per_pixel, blur_spacing), 0.0, None
    levels_run = None
    if method == "filter":
        rgb, reached, per_level, levels_run = atrous(guides, LEVELS if levels is None else levels,
                                                     stop_at)
        if times is not None:
            times["filter-level"] = per_level
    elif method == "oidn":
        rgb, reached = guides.flat(convolve(denoise_oidn(guides), kernel)), None
    else:
        raise ValueError(f"reconstruct: expected one of {', '.join(METHODS)}, got {method!r}")
    # Settled on the device: the holes are filled from settled pixels, and
    # the change is measured without a copy of the image to numpy.
    rgb = within_reach(rgb, guides)
    dr.eval(rgb)    # (so that hole filling is one kernel, compiled ahead)
    change = relative_change(rgb, guides)
    # A guided method makes RGB (holes included) itself: fill the rest only.
    out = np.array(tensor, dtype=np.float32, copy=True)
    if out.shape[-1] > 3 and not covered.all():
        out[..., 3:] = pull_push(tensor[..., 3:], weights)
    out[..., :3] = (guides.image(rgb) if reached is None
                     else fill_holes(rgb, reached, guides.shape))
    return out, change, levels_run


def within_reach(rgb: mi.Color3f, guides: "Guides") -> mi.Color3f:
    """``rgb`` (a guided result, one colour a pixel) with the luminance of
    each pixel brought back within ``guides.reach`` of the film's
    (``guides.film``; RGB scaled; a pixel with none left takes the film's
    value). With many samples a pixel's own mean is known to a few
    standard errors, and a result farther off is the denoiser's bias: OIDN
    lit the Cornell box's ceiling beside the light (83% of its error in 1%
    of the pixels). In the error study (BENCHMARKS.md) its relMSE there at
    1 s fell from 0.0020 to 0.00044, the filter's 0.00045. In a run bounded
    from 32 samples, renders at 0.25 s with fewer beside the light kept the
    bias (0.0026 against 0.0008), hence 16. With fewer samples still the
    standard error is itself too uncertain (heavy-tailed samples that
    happen to agree): bounded from 8, OIDN came out worse on sc98.dat at
    1 s in a trial."""
    y, y_film = mi.luminance(rgb), mi.luminance(guides.film)
    target = dr.clip(y, y_film - guides.reach, y_film + guides.reach)
    scaled = dr.select(y > 0, rgb * (target * dr.rcp(dr.maximum(y, 1e-30))), guides.film)
    return dr.select(target == y, rgb, scaled)


def relative_change(rgb: mi.Color3f, guides: "Guides") -> float:
    """How much reconstruction moved the pixels with samples, in relMSE
    terms. A filter that removed only noise moves them by about the noise's
    relMSE; by much more, it added bias (the error of the result is the move
    less the noise, plus twice what of the noise it kept).
    Measured on four scenes from 4 to 64 samples a pixel, a result that
    beat the raw image moved it by at most 1.55 times the estimated noise,
    and the one that did not (OIDN on the Cornell box at 64) by 2.1."""
    film = guides.film
    # The reference is unknown: the darker of the two stands for it, which
    # errs on the side of refusing.
    darker = dr.maximum(dr.minimum(rgb, film), 0.0)
    per_channel = dr.square(rgb - film) * dr.rcp(dr.square(darker) + 0.01)
    sampled = guides.noise.y > 0
    total = dr.sum(dr.select(sampled, per_channel.x + per_channel.y + per_channel.z, 0.0))
    count = dr.sum(dr.select(sampled, 3.0, 0.0))
    total, count = float(total[0]), float(count[0])
    return total / count if count else 0.0


# ---- What guided methods read ----------------------------------------------

class Guides:
    """The per-pixel inputs of the filter and the denoiser, made in one
    Dr.Jit kernel from the film's estimate and the PixelStats sums, and
    packed four floats a pixel so that a filter tap is two packet gathers:
    ``color4``: the estimate divided by the albedo (so that the filter blurs
    lighting, not texture) and the variance of the demodulated luminance of
    the pixel's mean (-1 where the pixel has no sample), from the pixel's
    own samples once it has OWN_VARIANCE_SAMPLES, pooled over its 3x3
    neighbours before (one or two samples say nothing alone); ``guide4``:
    the shading normal and the distance. ``film``: the film's estimate, one
    colour a pixel. ``reach``: how far a guided result may move each
    pixel's luminance (:func:`within_reach`). ``albedo``, ``normal``, ``mean``: what OIDN
    reads (``mean``: the box-filtered estimate). ``kernel``: the film's
    filter (:func:`film_kernel`), which averages the noise of neighbouring
    pixels in the film's estimate."""

    def __init__(self, film_rgb: np.ndarray, stats, kernel: np.ndarray | None = None):
        h, w = stats.height, stats.width
        self.shape = (h, w)
        self.width, self.height = dr.opaque(mi.Int32, w), dr.opaque(mi.Int32, h)
        self.film = color = self.flat(film_rgb)
        # The variance of a pixel of the film: that of a box pixel times the
        # sum of the squared (normalised) filter weights, in x and in y.
        film_share = 1.0 if kernel is None else float(np.sum(kernel ** 2)) ** 2
        (self.color4, self.guide4, self.albedo, self.normal, self.mean, self.noise,
         self.reach) = _prepare(color, stats.primary, stats.moments, self.width, self.height,
                                film_share)
        dr.eval(self.color4, self.guide4, self.albedo, self.normal, self.mean, self.noise,
                self.reach)

    def estimated_relmse(self) -> float:
        """The relMSE that the raw image's noise alone is expected to have
        (per channel, the variance of each pixel's mean over its value
        squared plus 0.01, as :func:`timebound.metrics.relmse` measures
        error), over the pixels with samples; inf when none has."""
        total, count = (float(v) for v in dr.sum(self.noise, axis=1).numpy().ravel())
        return total / count if count else float("inf")

    def sampled(self) -> np.ndarray:
        """Which pixels have samples of their own (H x W, float32 0 or 1)."""
        return np.array(self.noise.y, dtype=np.float32).reshape(self.shape)

    def sparse(self) -> bool:
        """Whether some pixel has no sample of its own."""
        return bool(dr.any(self.noise.y == 0.0))

    def image(self, rgb: mi.Color3f) -> np.ndarray:
        """One colour a pixel, as H x W x 3."""
        return np.asarray(dr.ravel(rgb), dtype=np.float32).reshape(*self.shape, 3)

    @staticmethod
    def flat(image: np.ndarray) -> mi.Color3f:
        """An H x W x 3 image as one colour a pixel."""
        return dr.unravel(mi.Color3f, mi.Float(np.ravel(np.asarray(image, np.float32))))


#: The variance in ``Guides.color4`` of a pixel without a sample.
HOLE = -1.0
#: Samples from which a pixel's own variance replaces its neighbourhood's.
OWN_VARIANCE_SAMPLES = 8
#: A guided result keeps the luminance of each pixel with TRUSTED_SAMPLES
#: samples or more within TRUSTED_REACH standard errors of the film's
#: estimate there (:func:`within_reach`).
TRUSTED_SAMPLES = 16
TRUSTED_REACH = 3.0
#: Samples a 3x3 neighbourhood needs for its own variance estimate; with
#: fewer, the image's typical relative variance (each pixel's capped at
#: MAX_RELATIVE_VARIANCE, so that a few fireflies do not set it).
MIN_POOLED_SAMPLES = 4
MAX_RELATIVE_VARIANCE = 16.0


def _prepare(color, primary, moments, width, height, film_share):
    from .integrators.features import MOMENT_CHANNELS as M, PRIMARY_CHANNELS as P
    n = dr.width(color)
    idx = dr.arange(mi.Int32, n)
    x, y = idx % width, idx // width
    hits = dr.gather(mi.Float, primary, idx * P + 7)
    per_hit = dr.rcp(dr.maximum(hits, 1.0))
    albedo = mi.Color3f([dr.gather(mi.Float, primary, idx * P + k) for k in range(3)]) * per_hit
    normal = mi.Vector3f([dr.gather(mi.Float, primary, idx * P + 3 + k)
                          for k in range(3)]) * per_hit
    distance = dr.gather(mi.Float, primary, idx * P + 6) * per_hit
    samples = dr.gather(mi.Float, moments, idx * M + 4)
    mean = mi.Color3f([dr.gather(mi.Float, moments, idx * M + k)
                       for k in range(3)]) * dr.rcp(dr.maximum(samples, 1.0))
    # Sample variance of luminance over the 3x3 neighbourhood.
    s0, s1, s2 = mi.Float(0.0), mi.Float(0.0), mi.Float(0.0)
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            qx, qy = x + dx, y + dy
            inside = (qx >= 0) & (qx < width) & (qy >= 0) & (qy < height)
            q = (qy * width + qx) * M
            rgb = mi.Color3f([dr.gather(mi.Float, moments, q + k, inside) for k in range(3)])
            s0 += dr.gather(mi.Float, moments, q + 4, inside)
            s1 += mi.luminance(rgb)
            s2 += dr.gather(mi.Float, moments, q + 3, inside)
    own = samples >= OWN_VARIANCE_SAMPLES
    s0 = dr.select(own, samples, s0)
    s1 = dr.select(own, mi.luminance(mean) * samples, s1)
    s2 = dr.select(own, dr.gather(mi.Float, moments, idx * M + 3), s2)
    sample_var = dr.maximum(s2 - s1 * s1 * dr.rcp(dr.maximum(s0, 1.0)), 0.0) * dr.rcp(
        dr.maximum(s0 - 1.0, 1.0))
    has = samples > 0
    # Where the neighbourhood holds too few samples to say anything (the
    # isolated samples of a sparse first pass), the pixel takes the image's
    # typical relative variance: counted as noise-free, an isolated sample
    # would stop the filter at every difference and be kept as it is.
    pooled = s0 >= MIN_POOLED_SAMPLES
    y_raw = mi.luminance(mean)
    relative = dr.minimum(sample_var * dr.rcp(dr.maximum(dr.square(y_raw), 1e-12)),
                          MAX_RELATIVE_VARIANCE)
    counted = pooled & has & (y_raw > 0)
    # Made once: the reductions below would each launch the neighbourhood's
    # gathers again, and the kernel after them a third time.
    dr.eval(sample_var, pooled, relative, counted)
    n_counted = dr.sum(dr.select(counted, 1.0, 0.0))
    typical = dr.select(n_counted > 0, dr.sum(dr.select(counted, relative, 0.0))
                        * dr.rcp(dr.maximum(n_counted, 1.0)), 1.0)
    sample_var = dr.select(pooled, sample_var, typical * dr.square(y_raw))
    var_mean = dr.select(has, sample_var * dr.rcp(dr.maximum(samples, 1.0)), 0.0)
    # Per channel, as relMSE counts error: the noise of a channel taken
    # proportional to its share of the luminance.
    y_mean = dr.maximum(mi.luminance(mean), 1e-12)
    share = dr.square(mean / y_mean)
    per_channel = (share.x / (dr.square(mean.x) + 0.01) + share.y / (dr.square(mean.y) + 0.01)
                   + share.z / (dr.square(mean.z) + 0.01)) / 3.0
    noise = mi.Vector2f(dr.select(has, film_share * var_mean * per_channel, 0.0),
                        dr.select(has, 1.0, 0.0))
    demod = dr.select(hits > 0, dr.maximum(albedo, MIN_ALBEDO), 1.0)
    y_demod = dr.maximum(mi.luminance(demod), 1e-3)
    irradiance = color / demod
    # Only pixels with samples of their own take part: where the film has
    # weight from a neighbour's sample only, its value is not demodulated.
    color4 = pack4(mi.Vector4f(irradiance.x, irradiance.y, irradiance.z,
                               dr.select(has, var_mean / (y_demod * y_demod), HOLE)), idx)
    guide4 = pack4(mi.Vector4f(normal.x, normal.y, normal.z, distance), idx)
    # How far a guided result may take a well-sampled pixel's luminance.
    reach = dr.select(samples >= TRUSTED_SAMPLES,
                      TRUSTED_REACH * dr.sqrt(film_share * var_mean), dr.inf)
    return color4, guide4, demod, normal, mean, noise, reach


# ---- The a-trous filter -------------------------------------------------

#: Taps of the a-trous transform (a 3x3 binomial kernel: a third of the
#: cost of the 5x5 B3 spline, for the same footprint with one more level).
_TAPS = ((-1, 1 / 4), (0, 1 / 2), (1, 1 / 4))
#: Dilations 1, 2, 4, 8, 16: a footprint of about 60 pixels. Where the time
#: left is shorter, the filter runs fewer levels: on films of half a sample
#: a pixel or more each of the first three lowers the error (``timebound
#: bench filter-levels``: one level left 0.31-0.58 times the relMSE of
#: filling the holes only, three 0.07-0.38 times), and the last two lower
#: it further on three scenes of four.
LEVELS = 5
#: Edge-stopping: normal exponent, relative distance, luminance in standard
#: deviations of the pixel's noise (SVGF's values where they exist; the
#: normal exponent is 2^NORMAL_SQUARINGS).
NORMAL_SQUARINGS = 7
SIGMA_DISTANCE = 0.1
SIGMA_LUMINANCE = 4.0


def atrous(guides: Guides, levels: int = LEVELS, stop_at: float | None = None
           ) -> tuple[mi.Color3f, mi.Bool | None, float, int]:
    """Filter the film's estimate with ``levels`` levels of the transform,
    fewer where the next level, at the time the levels so far took each,
    would end after ``stop_at`` (a ``time.perf_counter()`` time: levels
    slower than their model, on a machine whose cores are shared, stop
    before the deadline). Returns the filtered radiance, one colour a
    pixel, the pixels the filter reached (None: all of them; the others
    are holes, which :func:`fill_holes` fills), the seconds of one level
    and the levels run."""
    c4 = guides.color4
    t0 = time.perf_counter()
    run = 0
    while run < levels:
        c4 = _atrous_step(c4, guides.guide4, guides.width, guides.height,
                          dr.opaque(mi.Int32, 1 << run))
        dr.eval(c4)
        run += 1
        if stop_at is not None and run < levels:
            dr.sync_thread()
            now = time.perf_counter()
            if now + (now - t0) / run > stop_at:
                break
    dr.sync_thread()
    per_level = (time.perf_counter() - t0) / run
    n = dr.width(c4) // 4
    filtered = dr.gather(mi.Vector4f, c4, dr.arange(mi.UInt32, n))
    # The albedo put back first, then the holes filled from the filtered
    # pixels around them: a hole takes a neighbour's radiance, not one
    # neighbour's lighting times another's albedo.
    radiance = mi.Color3f(filtered.x, filtered.y, filtered.z) * guides.albedo
    reached = filtered.w != HOLE
    dr.eval(radiance, reached)
    return radiance, (None if dr.all(reached) else reached), per_level, run


#: Known pixels among its eight neighbours from which a hole takes theirs.
MIN_KNOWN_NEIGHBOURS = 3
#: A sorting network for eight values (19 compare-exchanges).
_SORT8 = ((0, 1), (2, 3), (4, 5), (6, 7), (0, 2), (1, 3), (4, 6), (5, 7), (1, 2), (5, 6),
          (0, 4), (3, 7), (1, 5), (2, 6), (1, 4), (3, 6), (2, 4), (3, 5), (3, 4))


def fill_holes(rgb: mi.Color3f, known: mi.Bool, shape: tuple) -> np.ndarray:
    """The image (``shape``: H x W; ``rgb`` and ``known`` flat, row by row)
    as H x W x 3, its holes filled (``known``: the pixels that are not). A
    hole with MIN_KNOWN_NEIGHBOURS known neighbours or more takes the one of
    median luminance (the lower one of an even count), which at an edge is
    one side of it, not a blend of both: beside a light, a blend is many
    times the wall it should be. The other holes, pull-push."""
    height, width = (dr.opaque(mi.Int32, n) for n in shape)
    idx = dr.arange(mi.Int32, dr.width(known))
    x, y = idx % width, idx // width
    # Made once, inf at the holes: a neighbour is then one gather, not four
    # (its colour and whether it is known); at 320x240 the kernel took 3.2
    # ms with four, 0.8 with one.
    known_luminance = dr.select(known, mi.luminance(rgb), dr.inf)
    dr.eval(known_luminance)
    luminance, source = [], []
    for dy in (-1, 0, 1):
        for dx in (-1, 0, 1):
            if dx or dy:
                qx, qy = x + dx, y + dy
                q = qy * width + qx
                inside = (qx >= 0) & (qx < width) & (qy >= 0) & (qy < height)
                luminance.append(dr.select(inside, dr.gather(mi.Float, known_luminance, q, inside),
                                           dr.inf))
                source.append(q)
    count = sum(mi.Int32(dr.isfinite(value)) for value in luminance)
    for i, j in _SORT8:
        swap = luminance[j] < luminance[i]
        luminance[i], luminance[j] = (dr.select(swap, luminance[j], luminance[i]),
                                      dr.select(swap, luminance[i], luminance[j]))
        source[i], source[j] = (dr.select(swap, source[j], source[i]),
                                dr.select(swap, source[i], source[j]))
    lower_median = (count - 1) // 2          # at most 3 of 8
    pick = source[0]
    for k in (1, 2, 3):
        pick = dr.select(lower_median == k, source[k], pick)
    take = ~known & (count >= MIN_KNOWN_NEIGHBOURS)
    out = dr.select(take, dr.gather(mi.Color3f, rgb, pick, take), rgb)
    filled = known | take
    dr.eval(out, filled)
    image = np.asarray(dr.ravel(out), dtype=np.float32).reshape(*shape, 3)
    filled = np.array(filled, dtype=np.float32).reshape(shape)
    return pull_push(image, filled, capped=True)


def compile_hole_filling() -> None:
    """Compile the kernel of :func:`fill_holes`, which only a filter on a
    first pass cut short reaches (warm-up renders trace whole passes): the
    first render to need it would pay 0.1 s for it."""
    known = mi.Bool(np.array([True, True, True, False]))
    rgb = mi.Color3f(np.ones((3, 4), np.float32))
    dr.eval(known, rgb)         # in memory, as a filter's output is
    fill_holes(rgb, known, (2, 2))


def _atrous_step(c4, guide4, width, height, step):
    """One level of the transform: every pixel with a sample gathers its 3x3
    taps at ``step`` pixels' spacing, weighted by the kernel and by how
    alike the normals, distances and luminances are; its variance is carried
    through. A hole stays one, level after level: it has no guides of its
    own to stop the filter at edges, and a hole filled at one level would
    keep that level's noise (its zero normal stops every later level at
    it). It is filled once the filter is done, from the filtered pixels."""
    n = dr.width(c4) // 4
    idx = dr.arange(mi.Int32, n)
    x, y = idx % width, idx // width
    p = dr.gather(mi.Vector4f, c4, idx)
    g_p = dr.gather(mi.Vector4f, guide4, idx)
    n_p, z_p = mi.Vector3f(g_p.x, g_p.y, g_p.z), g_p.w
    l_p = mi.luminance(mi.Color3f(p.x, p.y, p.z))
    inv_z = dr.rcp(SIGMA_DISTANCE * mi.Float(step) * z_p + 1e-6)
    inv_l = dr.rcp(SIGMA_LUMINANCE * dr.sqrt(dr.maximum(p.w, 0.0)) + 1e-10)
    sum_w, sum_v = mi.Float(0.0), mi.Float(0.0)
    sum_c = mi.Color3f(0.0)
    for dy, ky in _TAPS:
        qy = dr.clip(y + dy * step, 0, height - 1)
        for dx, kx in _TAPS:
            if dx == 0 and dy == 0:
                c_q, edge = p, mi.Float(1.0)
            else:
                q = qy * width + dr.clip(x + dx * step, 0, width - 1)
                c_q = dr.gather(mi.Vector4f, c4, q)
                g_q = dr.gather(mi.Vector4f, guide4, q)
                w_n = dr.maximum(dr.dot(n_p, mi.Vector3f(g_q.x, g_q.y, g_q.z)), 0.0)
                for _ in range(NORMAL_SQUARINGS):
                    w_n = w_n * w_n
                edge = w_n * dr.exp(-dr.abs(z_p - g_q.w) * inv_z
                                    - dr.abs(l_p - mi.luminance(mi.Color3f(c_q.x, c_q.y, c_q.z)))
                                    * inv_l)
            wt = dr.select(c_q.w != HOLE, kx * ky * edge, 0.0)
            sum_w += wt
            sum_c += wt * mi.Color3f(c_q.x, c_q.y, c_q.z)
            sum_v += wt * wt * dr.maximum(c_q.w, 0.0)
    inv = dr.rcp(sum_w)
    out = mi.Vector4f(sum_c.x * inv, sum_c.y * inv, sum_c.z * inv, sum_v * inv * inv)
    return pack4(dr.select(p.w != HOLE, out, p), idx)


# ---- Open Image Denoise ---------------------------------------------------

def denoise_oidn(guides: Guides) -> np.ndarray:
    """OIDN's RT filter on the box-filtered estimate (whose noise is
    independent between pixels, as OIDN expects), HDR, with the camera rays'
    albedo and normal; holes are filled first, in all three."""
    import pyoidn
    sampled = guides.sampled()
    images = [pull_push(guides.image(a), sampled) for a in (guides.mean, guides.albedo,
                                                            mi.Color3f(guides.normal))]
    color, albedo, normal = (np.ascontiguousarray(a, np.float32) for a in images)
    return pyoidn.denoise(np.maximum(color, 0.0), albedo=np.clip(albedo, 0.0, 1.0),
                          normal=np.clip(normal, -1.0, 1.0), hdr=True, quality="fast")


_oidn_ready = False


def fallbacks(requested: str, planned: str) -> tuple[str, ...]:
    """The guided methods a render reserves time for, tried in turn: for
    ``auto``, OIDN is backed by the filter."""
    if requested == "auto" and planned == "oidn":
        return ("oidn", "filter")
    return (planned,)


def finish(requested: str, planned: str, reason: str, tensor: np.ndarray, weights: np.ndarray,
           stats, time_left: float, costs, kernel=None,
           levels: int = LEVELS, pace: float = 1.0, samples_per_pixel: float = 1.0,
           blur_spacing: float = blur.DEFAULT_SPACING) -> tuple[np.ndarray, Reconstruction]:
    """Reconstruct the developed film with the planned method, where it
    still fits the time left (the filter with its planned ``levels``, or
    fewer where only those fit; the blur also where it ends within
    LATE_GRACE after the deadline; else the unbiased estimate). For ``auto``,
    each of :func:`fallbacks` in turn, keeping the first that passes: not
    when the noise is too low for a filter to help, the samples too sparse
    for OIDN (which needs a sample in every pixel), or the time left too
    short; and a result is refused when it moved the image by more than
    1.8 times the estimated noise (it added more bias than it removed noise).
    Without one, the unbiased estimate (``fill``). ``pace``: how many times
    their models' time this render's waves took (at least 1): on a machine
    whose cores are shared, the steps after them are as slow, so what still
    fits is judged at that pace. ``samples_per_pixel``, ``blur_spacing``:
    the blur's (see :func:`reconstruct`). Returns the image and what was
    done."""
    t0 = time.perf_counter()
    guides = Guides(tensor[..., :3], stats, kernel) if stats is not None else None
    estimate = guides.estimated_relmse() if guides is not None else None
    # What a guided method costs includes its inputs and, for auto, the
    # check of its result: that is what the planner must reserve.
    t_inputs = time.perf_counter() - t0
    times = {}
    holes = guides is not None and guides.sparse()
    # The filter fills the pixels without a sample of their own as well.
    filter_fills = costs("filter-holes").predict(weights.size) if holes else 0.0

    def done(method, why):
        return Reconstruction(method, why, time.perf_counter() - t0, estimate, cold, times,
                              holes)

    def run(method, levels_run=LEVELS):
        """``method``'s image, change and levels run; the filter's last
        levels keep the time its other steps are predicted to take."""
        nonlocal cold
        t = time.perf_counter()
        cold |= method == "oidn" and not _oidn_ready
        stop_at = None
        if method == "filter" and time_left != math.inf:
            rest = (max(0.0, shortened_filter(costs, 0).predict(weights.size) - t_inputs)
                    + filter_fills)
            stop_at = t0 + time_left - pace * rest
        image, change, ran = reconstruct(method, tensor, weights, guides, kernel, levels_run,
                                         times, stop_at, samples_per_pixel, blur_spacing)
        _oidn_ready_now(method)
        seconds = time.perf_counter() - t + (t_inputs if method in GUIDED else 0.0)
        if ran in (None, LEVELS):   # (a shortened filter's time is not the whole one's)
            times[model(method)] = seconds
        if method == "filter" and holes and ran is not None:
            # What filling its holes added to the filter's model of the
            # levels run (none ran on a film without samples): the model
            # of that step.
            times["filter-holes"] = max(
                0.0, seconds - shortened_filter(costs, ran).predict(weights.size))
        return image, change, ran

    def model(method) -> str:
        """The cost model that times ``method`` (the blur's, by its film)."""
        return blur.cost_kind(samples_per_pixel, blur_spacing) if method == "blur" else method

    def lateness(method) -> float:
        """How long after the deadline ``method`` is predicted to end, at
        its own pace (negative: before it)."""
        return (costs(model(method)).predict(weights.size)
                - (time_left - (time.perf_counter() - t0)))

    def late_by(method) -> float:
        """``lateness`` of the blur or the fill, 0 for the fill on a film
        without holes (it does nothing there)."""
        return lateness(method) if has_holes or method == "blur" else 0.0

    def in_time(method) -> bool:
        """Whether ``method`` (the blur or the fill) is predicted to end
        within LATE_GRACE of the deadline."""
        return late_by(method) <= LATE_GRACE

    def late_run(method, why):
        """Run ``method`` (the blur or the fill); its reason says when it
        was predicted to end after the deadline (within LATE_GRACE)."""
        late = late_by(method)
        if late > 0:
            why += (f"; run though predicted to end {late * 1e3:.1f} ms after the deadline: "
                    + ("holes left black" if has_holes else "the raw estimate")
                    + " cost more")
        return run(method)[0], done(method, why)

    def unbiased(why: str):
        """The unbiased estimate, its holes filled where that still fits
        (a last wave slower than planned may have taken the fill's time),
        or ends within LATE_GRACE of the deadline, at the fill's own pace:
        holes left black cost far more error than a guided method given up
        (at 20 ms on ``teapot.nff``, 0.40 against 0.12 filled), and a
        fill's misfit a few milliseconds."""
        if not in_time("fill"):
            return run("none")[0], done("none", why + "; no time left to fill the holes")
        return late_run("fill", why)

    def levels_that_fit(method, planned_levels) -> int:
        """How much of ``method`` still fits, now that the last wave's misfit
        is known: the most levels, up to those planned, whose plain
        prediction at the waves' pace does (the planner reserved the
        cautious one; the inputs, made already, are part of the model's
        cost); 0 where none does. OIDN fits whole or not at all."""
        left = time_left - (time.perf_counter() - t0) + t_inputs
        if method != "filter":
            return LEVELS if pace * costs(method).predict(weights.size) <= left else 0
        return next((n for n in range(planned_levels, 0, -1)
                     if pace * (shortened_filter(costs, n).predict(weights.size)
                                + filter_fills) <= left), 0)

    def shortened(why, levels_run):
        if levels_run in (None, levels):
            return why
        return f"{why}; {levels_run} of {LEVELS} levels: the time left"

    cold = False
    has_holes = not (weights > 0).all()
    if planned == "fill":
        return unbiased(reason)
    if planned == "blur":
        # At its own pace, as the fill (see unbiased): it too fills the
        # holes, which left black cost far more than its misfit (with the
        # waves' pace, 2 renders of 5 on env-lit.xml at 20 ms left them
        # black, 0.36 and 0.71 against 0.010-0.014 blurred).
        if not in_time("blur"):
            return unbiased(f"{reason}; blur: no time left: the unbiased estimate kept")
        return late_run("blur", reason)
    if planned not in GUIDED:
        return run(planned)[0], done(planned, reason)
    if requested != "auto":
        # Asked for, a guided method still runs only where the deadline
        # holds with it (a first wave may have been traced without its time).
        fitting = levels_that_fit(planned, levels)
        if not fitting:
            return unbiased(f"{planned}: asked for, no time left: the unbiased estimate kept")
        image, _, ran = run(planned, fitting)
        return image, done(planned, shortened(reason, ran))
    if estimate < NOISE_FLOOR:
        return unbiased(f"estimated noise (relMSE {estimate:.1e}) below {NOISE_FLOOR:.0e}: a "
                        f"filter would add more bias than it removes")
    refused = []
    for method in fallbacks(requested, planned):
        if method == "oidn" and holes:
            refused.append("OIDN: fewer than one sample in some pixels")
            continue
        fitting = levels_that_fit(method, levels)
        if not fitting:
            refused.append(f"{method}: no time left")
            continue
        image, change, ran = run(method, fitting)
        if change <= MAX_CHANGE * estimate:
            return image, done(method, shortened(reason if not refused else "; ".join(refused),
                                                 ran))
        refused.append(f"{method} moved the image by {change:.1e} (relMSE), more than "
                       f"{MAX_CHANGE:g} times the estimated noise {estimate:.1e}")
    return unbiased("; ".join(refused) + ": the unbiased estimate kept")


def _oidn_ready_now(method: str) -> None:
    global _oidn_ready
    _oidn_ready |= method == "oidn"
