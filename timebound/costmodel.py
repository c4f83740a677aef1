"""Online model of what a wave costs: ``seconds = fixed + per_lane * lanes``.

Two terms, each learned from the waves that say most about it: a wave's
misfit goes to the fixed cost in the share that the wave is small beside the
waves seen, to the cost per lane in the share that it is large (normalised
LMS on the regressor ``(1, lanes / typical)``), with exponential forgetting,
so the model follows the machine as it speeds up or slows down. Waves of one
size move only the prediction at that size. (A least-squares fit of both at
once swings wildly when the sizes seen are few and alike; a split by which
term of the model is larger left a fixed cost learnt as 0 there for good,
as no wave's per-lane part is then below it: the last, small waves of
renders on ``env-lit.xml`` took 1.7 times their prediction and more.) One model per kind
of wave; the models live for the process, so a second render of a scene
starts from what the first one measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


#: How fast the largest recent overrun is forgotten, per measurement.
PEAK_DECAY = 0.9
#: A measurement counts as at most this many times the model's prediction.
OUTLIER = 1.5
#: How fast the typical size of the waves seen is forgotten, per measurement.
TYPICAL_DECAY = 0.8


@dataclass
class LinearCost:
    fixed: float
    per_lane: float
    forget: float = 0.6
    samples: int = 0
    #: Recent overrun of the model (seconds), for cautious predictions: only
    #: waves slower than predicted threaten the deadline.
    spread: float = 0.0
    #: The largest recent overrun, decaying by PEAK_DECAY a measurement: what
    #: a step that runs once, last, must allow for (see :meth:`reserve`).
    peak: float = 0.0
    #: A decaying mean of the sizes measured: the scale at which a wave
    #: counts as small (its misfit then teaches the fixed cost).
    typical: float = 0.0

    def predict(self, lanes: int) -> float:
        return self.fixed + self.per_lane * lanes

    def upper(self, lanes: int) -> float:
        """A cautious prediction: the model plus twice its recent overrun,
        at most the largest overrun a measurement teaches (OUTLIER times
        the prediction): an overrun of the long waves of a 0.3 s render
        (tens of milliseconds) is not one of a 20 ms render's short waves,
        and in full it left those none that fit."""
        predicted = self.predict(lanes)
        return predicted * 1.05 + min(2.0 * self.spread, (OUTLIER - 1.0) * predicted)

    def reserve(self, lanes: int) -> float:
        """The time to keep for a step that runs once at the end of a render
        (developing, reconstructing): its misfit is the overshoot itself, so
        it allows for the largest recent overrun, not a typical one. On a
        machine whose cores are shared such a step (several short kernels)
        takes up to three times its usual time, now and then."""
        return max(self.upper(lanes), self.predict(lanes) * 1.05 + self.peak)

    def lanes_within(self, seconds: float) -> int:
        """The most lanes whose cautious prediction (:meth:`upper`) fits in
        ``seconds``: with twice the overrun, or with the largest one a
        measurement teaches, whichever allows more."""
        room = max((seconds - 2.0 * self.spread) / 1.05, seconds / (0.05 + OUTLIER)) - self.fixed
        lanes = room / max(self.per_lane, 1e-12)
        return 1 << 62 if math.isinf(lanes) else max(0, int(lanes))

    def update(self, lanes: int, seconds: float) -> None:
        predicted = self.predict(lanes)
        overrun = seconds - predicted
        if self.samples >= 3:
            # One wave far slower than the model (a thread descheduled, a
            # burst of page faults) moves it as one OUTLIER times slower
            # would: at a 20 ms budget, learnt in full, such a wave (21 ms
            # where 8 were usual) left the next two renders no wave that fit.
            # A lasting slowdown is still learnt, a factor at a time.
            seconds = min(seconds, OUTLIER * predicted)
        residual = seconds - predicted
        f = self.forget if self.samples else 0.0
        if self.samples >= 3:
            # The first waves correct the priors; their misfit says nothing of
            # how much the machine varies.
            self.spread = self.forget * self.spread + (1 - self.forget) * max(0.0, residual)
            # (in full: it is what a step run once must allow for)
            self.peak = max(overrun, PEAK_DECAY * self.peak, 0.0)
        self.typical = (lanes if not self.samples else
                        TYPICAL_DECAY * self.typical + (1 - TYPICAL_DECAY) * lanes)
        # The step moves the prediction at this size by (1 - f) of the misfit:
        # to the fixed cost the share 1 / (1 + r^2), r = lanes / typical.
        r2 = (lanes / self.typical) ** 2 if self.typical > 0 else 0.0
        step = (1 - f) * residual
        fixed = max(0.0, self.fixed + step / (1.0 + r2))
        if lanes:
            self.per_lane = max(1e-10, self.per_lane + (step - (fixed - self.fixed)) / lanes)
        self.fixed = fixed
        self.samples += 1

    def less(self, part: "LinearCost", count: int) -> "LinearCost":
        """The model of this step with ``count`` of its parts modelled by
        ``part`` left out (a filter with fewer levels); the misfit is this
        step's, and kept."""
        return LinearCost(fixed=max(0.0, self.fixed - count * part.fixed),
                          per_lane=max(0.0, self.per_lane - count * part.per_lane),
                          samples=self.samples, spread=self.spread, peak=self.peak)

    def as_dict(self) -> dict:
        return {"fixed_s": self.fixed, "per_lane_s": self.per_lane,
                "spread_s": self.spread, "peak_s": self.peak, "samples": self.samples}


def default_wave_cost() -> LinearCost:
    # Priors for a 2-core machine; replaced by measurements from the first waves.
    return LinearCost(fixed=3e-3, per_lane=1.5e-7)


def default_path_cost() -> LinearCost:
    # A whole path costs a few bounces.
    return LinearCost(fixed=3e-3, per_lane=6e-7)


def default_develop_cost() -> LinearCost:
    return LinearCost(fixed=1e-3, per_lane=4e-8)


def default_fill_cost() -> LinearCost:
    # Per pixel: pull-push hole filling, whatever the share traced; a
    # little above what renders on 2 cores measured (3.1-3.8 ms at 512x512,
    # 1.7-2.3 at 256x192: BENCHMARKS.md, "hole-filling"), as a prior that
    # is too low keeps the fill from running, so from being measured.
    return LinearCost(fixed=1.5e-3, per_lane=1.4e-8)


def default_filter_cost() -> LinearCost:
    # Per pixel: five levels of a 3x3 a-trous filter, and its inputs. A
    # small fixed part, so that the measurements refine the part per pixel
    # (the model serves every resolution).
    return LinearCost(fixed=5e-4, per_lane=2e-7)


def default_filter_level_cost() -> LinearCost:
    # Per pixel: one level of the a-trous filter (about 1.1 ms at 320x240).
    return LinearCost(fixed=1e-4, per_lane=1.4e-8)


def default_filter_holes_cost() -> LinearCost:
    # Per pixel: the holes a filter leaves filled (a median of the known
    # neighbours, then pull-push). About three times what renders on 2
    # cores take (3.2 ms at 320x240), a prior that warm-up, which fills
    # such holes, replaces: too high, it only keeps the filter from a
    # first render that warm-up skipped.
    return LinearCost(fixed=1e-3, per_lane=1.2e-7)


def default_blur_cost() -> LinearCost:
    # Per pixel: the blur of timebound.blur, about 5 ms at 512x512 on 2
    # cores (renders of teapot.nff at 50 ms: 5.1-5.3 ms).
    return LinearCost(fixed=1e-3, per_lane=2.5e-8)


def default_blur_sparse_cost() -> LinearCost:
    # Per pixel: the blur of a sparse film from its traced pixels (renders
    # of sc98.dat at 20 ms: 2.5 ms at 512x512).
    return LinearCost(fixed=1e-3, per_lane=1e-8)


def default_oidn_cost() -> LinearCost:
    # Per pixel: OIDN's "fast" quality on 2 cores (about 45 ms at 256x256).
    return LinearCost(fixed=5e-4, per_lane=7e-7)
