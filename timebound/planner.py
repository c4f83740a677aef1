"""Sizing waves against the deadline.

The planner turns the time left into the next wave: how many lanes, in
place or on a subset of slots, and whether it may start new camera samples.
Its inputs are counts and times only (the cost models, the share of lanes
whose path goes on after a wave), so it knows nothing of shading or order.

Near the deadline it stops starting camera samples and lets the paths in
flight drain: a path cut by the deadline is biased (it misses the light of
its later bounces), so the last waves are better spent finishing paths than
starting ones that cannot finish. Births stop when the time left no longer
covers a wave, the drain of what that wave leaves in flight, and the finish.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from . import identity
from .costmodel import (LinearCost, default_blur_cost, default_blur_sparse_cost,
                        default_develop_cost, default_fill_cost, default_filter_cost,
                        default_filter_holes_cost, default_filter_level_cost,
                        default_oidn_cost, default_path_cost, default_wave_cost)

#: Smallest wave worth launching under a deadline.
MIN_WAVE = 256
#: Paths in flight below which a drain is not worth planning for: cut by the
#: deadline, so few paths bias the image by a negligible share of its samples.
DRAIN_END = 2048
#: No wave's per-lane work may be predicted to take more than this share of
#: the time left: waves shrink as the deadline nears, so that the last one,
#: whose misfit (which grows with its size) is the overshoot, is small.
SHRINK = 0.5
#: First waves under a deadline, before the cost model has data.
PROBE_WAVE = 4096
#: Below this share of live slots, a wave runs on the live slots only.
IN_PLACE_MIN_USE = 0.6
#: The kinds of waves of whole paths.
WHOLE_PATHS = ("paths", "paths-local")
#: Splatting a wave of whole paths onto a film of up to
#: ``dr.expand_threshold()`` values, Dr.Jit's LLVM backend gives each
#: thread a copy of the film, then sums the copies: no atomics, but a cost
#: in every wave that grows with the film (at 512x512 on 2 cores, 1-2 ms
#: of a wave's fixed cost). A "paths-local" wave splats with atomics
#: instead, pre-reduced within each packet (``dr.ReduceMode.Local``),
#: which costs more a lane. Waves of 2K-131K lanes at 512x512, the two
#: ways interleaved in one process: ``teapot.nff`` 2.15 ms + 349 ns a lane
#: expanded, 1.45 ms + 384 ns local; ``sc98.dat`` 3.46 ms + 631 ns, 1.33
#: ms + 717 ns (local is the faster up to 20-25K lanes). Until measured,
#: the local model is taken to save EXPAND_COST seconds per value of the
#: film and thread; it costs LOCAL_PER_LANE times as much a lane.
EXPAND_COST = 0.8e-9
LOCAL_PER_LANE = 1.15
#: Films whose copies are predicted to cost less than this a wave splat
#: the one way only: a choice between two models that differ by less than
#: their misfit is a choice by noise. Offered on the 256x256 films of
#: ``bench deadline`` (copies of about 0.4 ms), the p99 at 0.1 s under
#: load was 5.3 ms (bound 5; one render 82.7 ms late); not offered, 2.9.
LOCAL_MIN_SAVING = 0.5e-3

#: Cost models live for the process, one per (scene, kind of wave).
_costs: dict[tuple, LinearCost] = {}


#: Reconstruction methods whose cost depends on the film, not the scene: one
#: model each per film size for the process (and one of a level of the
#: filter, for a filter shortened to the time left, and one of filling the
#: holes it leaves, which it does in a way of its own). (Their fixed part, kernel
#: launches and numpy's set-up, is a large share on small films, and the model
#: learns mostly its part per pixel: shared by every size, renders of a
#: 512x512 film moved the prediction for a 128x128 one from 3.7 to 2.2 ms.)
_SCENE_FREE = {"filter": default_filter_cost, "filter-level": default_filter_level_cost,
               "filter-holes": default_filter_holes_cost, "oidn": default_oidn_cost,
               "blur": default_blur_cost, "blur-sparse": default_blur_sparse_cost}


def film_key(pixels: int) -> tuple:
    """The key that the models of a film size's reconstructions live under."""
    return ("film", pixels)


def cost(scene_key, kind: str, pixels: int | None = None) -> LinearCost:
    """The model of a kind of wave or step of the scene keyed ``scene_key``;
    of a reconstruction, of a film of ``pixels`` pixels."""
    if kind in _SCENE_FREE:
        if not pixels:
            raise ValueError(f"cost: the model of {kind!r} is per film size: give its pixels")
        return _costs.setdefault((film_key(pixels), kind), _SCENE_FREE[kind]())
    prior = (default_fill_cost if kind == "fill" else
             default_develop_cost if kind.startswith("finish") else
             default_path_cost if kind.startswith("paths") else default_wave_cost)
    return _costs.setdefault((scene_key, kind), prior())


def forget(scene_key) -> None:
    """Drop what was measured for this scene (after a warm-up's first,
    compiling and page-faulting waves, which say nothing of later ones)."""
    for key in [k for k in _costs if k[0] == scene_key]:
        del _costs[key]
    _survival.pop(scene_key, None)


identity.on_release(forget)


def rescale(factor: float) -> None:
    """Scale every model's cost per lane (Dr.Jit's thread count changed by
    1 / ``factor``); the fixed costs, mostly Python's, stay."""
    for model in _costs.values():
        model.per_lane *= factor


def costs_of(scene_key, pixels: int) -> dict:
    """What is known of a render's costs: its scene's waves and steps, and
    the reconstructions of its film's size."""
    return {kind: model.as_dict() for (key, kind), model in _costs.items()
            if key in (scene_key, film_key(pixels))}


@dataclass
class WavePlan:
    kind: str           # "in_place", "subset", "paths" or "paths-local"
    lanes: int          # 0: nothing fits, stop
    births: int         # camera samples this wave may start


class Planner:
    def __init__(self, scene_key, shadows: str, capacity: int, largest_wave: int,
                 deadline: float, whole_paths: bool = False, pixels: int = 1,
                 reconstruction="fill", features: str = "",
                 filter_levels_left_out: int = 0, expanded_splats: float = 0.0,
                 splats: str = "auto"):
        self.key, self.capacity, self.largest_wave = scene_key, capacity, largest_wave
        self.has_deadline = deadline != math.inf
        self.whole_paths = whole_paths
        self.pixels = pixels
        #: Set once the film has weight in every pixel: no hole to fill then.
        self.covered = False
        # Waves that also record per-pixel statistics ("features" for a
        # guided reconstruction, "moments" for a policy) are other kernels,
        # with costs of their own.
        self._suffix = "+" + features if features else ""
        self.paths = self.cost("paths")
        #: The model of waves of whole paths that splat with atomics
        #: (``splats``: "local", or "auto" where the others splat onto
        #: per-thread copies of the film that cost LOCAL_MIN_SAVING or more:
        #: ``expanded_splats``, the film's values times the threads; else
        #: None: every wave is of "paths").
        self.splats = splats
        offered = splats == "auto" and EXPAND_COST * expanded_splats >= LOCAL_MIN_SAVING
        self.paths_local = (self._local_model(expanded_splats)
                            if splats == "local" or offered else None)
        # Pull-push fills holes for every method but "none" and the blur
        # (which fills them itself); the guided methods (filter, OIDN) and
        # the blur planned run after it, at every render, the filter less
        # the levels planned left out.
        methods = (reconstruction,) if isinstance(reconstruction, str) else tuple(reconstruction)
        self.fill = (cost(scene_key, "fill")
                     if methods not in (("none",), ("blur",), ("blur-sparse",)) else None)
        self.guided = [self.cost(m).less(self.cost("filter-level"), filter_levels_left_out)
                       if m == "filter" else self.cost(m) for m in methods if m in _SCENE_FREE]
        self.fills_holes = "filter" in methods
        self.filter_holes = self.cost("filter-holes")
        self.in_place = self.cost("in_place")
        self.subset = self.cost("subset")
        self.finish = cost(scene_key, "finish-" + shadows)
        self.survival = _survival.get(scene_key, 0.7)

    def reserve_after(self, traced: int) -> float:
        """Time to reconstruct the image after the last wave, if by then
        ``traced`` camera samples were traced: every guided method planned
        (``reconstruction``: a method or a sequence of them, tried in turn),
        and hole filling while the samples may not cover the image (one per
        pixel) and the film was not seen covered, or the filter is planned
        (its own way then)."""
        reserve = sum(model.reserve(self.pixels) for model in self.guided)
        # (The filter fills the pixels without a sample of their own, which
        # the film's filter may have covered with its neighbours' weight.)
        if (self.fill is not None and traced < self.pixels
                and (not self.covered or self.fills_holes)):
            reserve += (self.filter_holes if self.fills_holes else self.fill).reserve(self.pixels)
        return reserve

    def _local_model(self, expanded_splats: float) -> LinearCost:
        """The model of "paths-local" waves: its cost a lane LOCAL_PER_LANE
        times that of "paths" (its waves are the small ones, which say
        little of it: learnt from them alone, it came out 1.5-1.7 times on
        ``sc98.dat``), its fixed cost learnt, and until one is measured the
        fixed cost of "paths" less the copies of the film (EXPAND_COST)."""
        local = self.cost("paths-local")
        if not local.samples:
            local.fixed = max(0.0, self.paths.fixed - EXPAND_COST * expanded_splats)
            local.spread, local.peak = self.paths.spread, self.paths.peak
        local.per_lane = LOCAL_PER_LANE * self.paths.per_lane
        return local

    def cost(self, kind: str) -> LinearCost:
        """The model of a kind of wave (of this render's kernels) or of a
        finishing step."""
        if kind in (*WHOLE_PATHS, "in_place", "subset"):
            kind += self._suffix
        return cost(self.key, kind, self.pixels)

    def observe(self, lanes: int, finished: int) -> None:
        """Learn the share of lanes whose path goes on after a wave."""
        if lanes:
            self.survival = 0.7 * self.survival + 0.3 * (1.0 - finished / lanes)
            _survival[self.key] = self.survival

    def drain_time(self, in_flight: float) -> float:
        """Time for waves on the paths in flight until fewer than DRAIN_END
        are left: a geometric series of shrinking waves. (The misfit of
        independent waves adds up as the square root of their number.)"""
        if in_flight < DRAIN_END:
            return 0.0
        s = min(self.survival, 0.95)
        waves = math.ceil(math.log(DRAIN_END / in_flight) / math.log(s)) if s > 0 else 1
        lanes = in_flight * (1 - s ** waves) / (1 - s)
        return 1.05 * (waves * self.subset.fixed + self.subset.per_lane * lanes) \
            + 2.0 * math.sqrt(waves) * self.subset.spread

    def plan(self, n_alive: int, n_camera: int, time_left: float,
             remaining: int | None = None, next_rank: int = 0) -> WavePlan:
        """The next wave, for ``n_alive`` paths in flight, ``n_camera`` camera
        samples that could start now (of ``remaining`` not yet started, the
        next of rank ``next_rank``)."""
        if self.whole_paths:
            return self._plan_paths(remaining if remaining is not None else n_camera, time_left,
                                    next_rank)
        if not self.has_deadline:
            if self._in_place_possible(n_alive + n_camera):
                return WavePlan("in_place", self.capacity, n_camera)
            return WavePlan("subset", min(n_alive + n_camera, self.largest_wave), n_camera)
        reserve = self.finish.reserve(MIN_WAVE) + self.reserve_after(next_rank)
        if self.subset.samples >= 3:
            n_camera = self._births_that_fit(n_alive, n_camera, time_left - reserve)
        candidates = n_alive + n_camera
        if candidates == 0:
            return WavePlan("subset", 0, 0)
        in_place = self._in_place_cost()
        if (n_camera and self._in_place_possible(candidates) and in_place <= SHRINK * time_left
                and in_place + self.drain_time(self.capacity * self.survival)
                + reserve <= time_left):
            return WavePlan("in_place", self.capacity, n_camera)
        # A subset wave of l lanes leaves at most n_alive + l paths to finish:
        # subset(l) + finish(n_alive + l) <= time_left.
        sub, fin = self.subset, self.finish
        room = (time_left - fin.reserve(n_alive) - self.reserve_after(next_rank)
                - 2.0 * sub.spread)
        per_lane = 1.05 * (sub.per_lane + fin.per_lane)
        lanes = int(max(0.0, room / 1.05 - sub.fixed) / per_lane) if per_lane > 0 else 0
        shrink = int(SHRINK * time_left / max(sub.per_lane, 1e-12))
        lanes = min(lanes, candidates, self.largest_wave, shrink)
        if sub.samples < 3:
            # Until the model has seen a few waves, probe with small ones.
            lanes = min(lanes, PROBE_WAVE << (2 * sub.samples))
        # Below MIN_WAVE a wave is not worth its fixed cost, unless it ends
        # the render's work (a wave of one lane would compile a kernel of its own).
        ends_the_work = lanes == candidates and n_camera == (remaining or 0)
        if lanes < MIN_WAVE and not (ends_the_work and lanes >= 2):
            return WavePlan("subset", 0, 0)
        return WavePlan("subset", lanes, n_camera)

    def _plan_paths(self, remaining: int, time_left: float, next_rank: int) -> WavePlan:
        """A wave of whole paths: as many camera samples as fit, with time
        left to develop; nothing stays in flight, so nothing to drain."""
        lanes = most = min(remaining, self.largest_wave)
        kind = "paths-local" if self.splats == "local" else "paths"
        if self.has_deadline:
            m = self.paths_local if self.splats == "local" else self.paths
            if self.splats == "auto" and self.paths_local is not None:
                # The way of splatting whose plain prediction fits more lanes
                # in the time left (by the cautious one, the model less
                # often measured, whose misfit is smaller, would win).
                room = time_left - self.finish.reserve(0) - self.reserve_after(next_rank)
                local = self.paths_local
                if (room - local.fixed) / local.per_lane > (room - m.fixed) / m.per_lane:
                    kind, m = "paths-local", local

            def fitting(reserve):
                return min(most, m.lanes_within(time_left - reserve),
                           int(SHRINK * time_left / max(m.per_lane, 1e-12)))
            # Hole filling needs time only if this wave leaves the first pass
            # unfinished.
            develop = self.finish.reserve(0)
            lanes = fitting(develop + self.reserve_after(self.pixels))
            if next_rank + lanes < self.pixels:
                with_fill = fitting(develop + self.reserve_after(next_rank))
                # A first wave too small to launch with that time kept is
                # traced without it, and one too small beside the guided
                # method's time without that too: samples with their holes
                # left black beat no samples (the fill and the method then
                # run only if they still fit).
                if with_fill >= MIN_WAVE or next_rank > 0:
                    lanes = with_fill
                elif lanes < MIN_WAVE:
                    lanes = fitting(develop)
            if m.samples < 3:
                lanes = min(lanes, PROBE_WAVE << (2 * m.samples))
            if lanes < MIN_WAVE and not (lanes == remaining and lanes >= 2):
                return WavePlan(kind, 0, 0)
        return WavePlan(kind, lanes, lanes)

    def _in_place_cost(self) -> float:
        """Until measured, an in-place wave is taken to cost what a subset
        wave of as many lanes costs (which also gathers and scatters)."""
        if self.in_place.samples:
            return self.in_place.upper(self.capacity)
        return self.subset.upper(self.capacity)

    def _in_place_possible(self, candidates: int) -> bool:
        return (self.largest_wave >= self.capacity
                and candidates >= IN_PLACE_MIN_USE * self.capacity)

    def _births_that_fit(self, n_alive: int, n_camera: int, time_left: float) -> int:
        """The most camera samples to start now such that this wave and the
        drain of what it leaves in flight still end before the deadline."""
        def fits(births: int) -> bool:
            lanes = min(n_alive + births, self.largest_wave)
            return (self.subset.upper(lanes) + self.drain_time(lanes * self.survival)
                    <= time_left)
        if fits(n_camera):
            return n_camera
        lo, hi = 0, n_camera
        while lo < hi:
            mid = (lo + hi + 1) // 2
            lo, hi = (mid, hi) if fits(mid) else (lo, mid - 1)
        return lo


_survival: dict = {}
