"""The scheduler: waves until the work is done or the deadline comes.

It owns time and nothing else: which records go next is the policy's call,
what a wave computes is the integrator's. Each wave is timed after
``dr.sync_thread()`` (Dr.Jit's LLVM backend returns before the work is done)
and fed to the cost model, which sizes the next wave to fit the time left
minus the time develop will need. Waves are never preempted, so the last
wave bounds the overshoot.
"""

from __future__ import annotations

import math
import signal
import threading
import time
from dataclasses import dataclass

import drjit as dr
import mitsuba as mi
import numpy as np

from .analysis import allowed_switches, analyze
from .background import single_sample_pixels
from .film import block_covers_film, block_weight, coverage, sample_footprint
from .planner import WHOLE_PATHS, Planner, costs_of
from .planner import cost as planner_cost
from . import frozen, gain, identity, machine, reconstruct
from .integrators.features import PixelStats
from .integrators.lights import choice_for
from .integrators.records import Records, record_type
from .integrators.wave import (CameraSetup, WaveSettings, run_wave, spawn_camera_records,
                               splat_paths, trace_paths)
from .options import RenderOptions
from .policies import plans_single_samples, resolve_policy, weighs_samples
from .pool import Pool
from .report import Report

#: The most that the pace of a render's waves (their time over their
#: models') stretches what reconstruction predicts: beside a second process
#: busy on one core, a wave took 1.7 times its model and the filter's hole
#: filling after it 1.9 times.
MAX_PACE = 3.0


class WaveStages:
    """The three stages of a wave for one render: birth of camera records
    (in the policy's order), the bounce, and the splat of finished paths;
    ``stats`` (a PixelStats, or None) gathers what reconstruction reads;
    ``lights`` (a LightChoice, or None: the scene's) chooses the emitter
    each vertex samples."""

    def __init__(self, scene, camera, policy, block, settings, stats=None, lights=None,
                 scene_key: int | None = None):
        self.scene, self.camera, self.policy = scene, camera, policy
        #: The scene's key (:func:`timebound.identity.scene_key`).
        self.scene_key = identity.scene_key(scene) if scene_key is None else scene_key
        self.block, self.settings, self.stats = block, settings, stats
        self.lights = lights
        self._frozen_key = None

    def frozen_key(self) -> tuple | None:
        """What a whole-path wave's graph holds as constants, for a frozen
        wave (:mod:`timebound.frozen`): the settings, the camera's and the
        statistics' constants, the policy's, and the kinds of the scene's
        objects (a graph calls each by its kind); None where the policy's
        ``camera_sample`` is its own (its arrays are not known) or it weighs
        its samples."""
        camera_arrays = self.policy.camera_arrays()
        if camera_arrays is None or self.settings.film_weights:
            return None
        if self._frozen_key is None:
            scene = self.scene
            kinds = tuple(type(obj).__name__ for obj in
                          [*scene.shapes(), *(s.bsdf() for s in scene.shapes()),
                           *scene.emitters()])
            self._frozen_key = (self.scene_key, kinds, self.settings,
                                camera_arrays[0],
                                self.camera.frozen_constants(),
                                None if self.stats is None else self.stats.frozen_constants(),
                                None if self.lights is None else self.lights.count)
        return self._frozen_key

    def frozen_arrays(self) -> tuple:
        """Every array a whole-path wave reads or writes outside the scene's
        objects (which Dr.Jit traverses): the film's block, the camera's,
        the policy's tables, the statistics, the emitters' shares."""
        return (self.scene, self.block, self.camera.frozen_arrays(), self.policy.camera_arrays()[1],
                None if self.stats is None else self.stats.frozen_arrays(),
                None if self.lights is None else self.lights.frozen_arrays())

    def save_outputs(self) -> tuple:
        """A copy of what a wave writes (the film's block, the statistics),
        to undo a wave that ran in part (a frozen wave's refused recording)."""
        b = self.block
        block = mi.ImageBlock(mi.TensorXf(dr.copy(b.tensor().array), b.tensor().shape),
                              b.offset(), b.rfilter(), b.has_border(), b.normalize(),
                              b.coalesce())
        stats = (None if self.stats is None else
                 (dr.copy(self.stats.primary), dr.copy(self.stats.moments)))
        dr.eval(block.tensor(), stats)
        return block, stats

    def restore_outputs(self, saved: tuple) -> None:
        block, stats = saved
        self.block.clear()
        self.block.put_block(block)
        if stats is not None:
            self.stats.primary, self.stats.moments = stats

    def outputs(self) -> tuple:
        """What the stages accumulate across waves, to evaluate each wave."""
        if self.stats is None:
            return (self.block.tensor(),)
        return self.block.tensor(), self.stats.primary, self.stats.moments

    def spawn(self, rank: mi.UInt32) -> Records:
        pixel, sample = self.policy.camera_sample(rank)
        weight = self.policy.film_weight(rank) if self.settings.film_weights else None
        return spawn_camera_records(self.scene, self.camera, pixel, sample, rank,
                                    self.settings, weight)

    def bounce(self, records: Records):
        return run_wave(self.scene, records, self.settings, self.stats, self.lights)

    def paths(self, records: Records):
        return trace_paths(self.scene, records, self.settings, self.stats, self.lights)

    def splat(self, records: Records) -> None:
        splat_paths(self.block, records, stats=self.stats)


@dataclass
class RenderOutput:
    tensor: mi.TensorXf
    report: Report
    coverage: np.ndarray
    timeline: list
    #: The developed film before reconstruction (H x W x C; untraced pixels 0).
    raw: np.ndarray | None = None
    #: The PixelStats recorded for a guided reconstruction or a policy that
    #: reads them (None otherwise).
    features: object = None


class _Interrupt:
    """Turns Ctrl-C into a request to stop after the current wave, so that a
    wave is never left half-applied and the partial image is kept."""

    def __init__(self):
        self.requested = False
        self._previous = None

    def __enter__(self):
        if threading.current_thread() is threading.main_thread():
            self._previous = signal.signal(signal.SIGINT, self._handle)
        return self

    def _handle(self, *_):
        self.requested = True

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)


def finish_queued_work() -> float:
    """Evaluate what is scheduled and wait for the kernels already running;
    returns the seconds that took."""
    t0 = time.perf_counter()
    dr.eval()
    dr.sync_thread()
    return time.perf_counter() - t0


def render_scene(scene: mi.Scene, sensor: mi.Sensor, options: RenderOptions,
                 start: float | None = None, progress=None,
                 timeline: tuple = ()) -> RenderOutput:
    """Render ``sensor``'s view of ``scene`` under ``options``. ``start`` is
    the ``time.perf_counter()`` at which the caller's clock started.

    ``timeline``: render times (seconds of the render's own clock) at which
    to keep a snapshot of the image it would return if stopped there. Each
    is taken after the first wave that ends past its time; the time a
    snapshot takes is kept out of the render's clock (the deadline moves by
    as much), so snapshots do not change what the render does in its time.

    Dr.Jit work queued before the call is finished first, off the clock
    (``start`` moves by its time, ``Report.queued_wait``): Dr.Jit runs
    kernels asynchronously (``mi.render`` returns before its image is
    computed), and a wave's kernels would queue behind it. Rendered right
    after a 4-spp ``mi.render`` of ``sc98.dat`` (130 ms of kernels still
    running), a 20 ms render took 138 ms and traced no sample."""
    queued_wait = finish_queued_work()
    start = time.perf_counter() if start is None else start + queued_wait
    pending_snapshots = sorted(float(t) for t in timeline)
    snapshots = []
    budget = options.budget
    deadline = math.inf if budget is None or math.isinf(budget) else start + budget

    threads = machine.adapt_threads(options.threads)
    key = identity.scene_key(scene)
    film = sensor.film()
    film.prepare([])
    block = film.create_block()
    width, height = (int(v) for v in film.crop_size())
    spp = options.spp or sensor.sampler().sample_count()
    if width * height * spp >= 1 << 32:
        raise ValueError(f"spp: at most {((1 << 32) - 1) // (width * height)} samples per "
                         f"pixel for a {width}x{height} image (camera samples are numbered "
                         f"with 32 bits), got {spp}")
    policy = resolve_policy(options.policy)
    policy.prepare(width, height, spp, options.seed)
    camera = CameraSetup(sensor, options.seed)
    whitted = options.style == "whitted"
    needs = analyze(scene) if options.specialize or whitted else None
    allowed = allowed_switches(options.specialize)
    switches = [name for name in needs.switches() if name in allowed] if allowed else []
    if "one-sample-background" in allowed and spp > 1 and plans_single_samples(policy):
        single = single_sample_pixels(scene, sensor)
        if single is not None:
            policy.plan_single_samples(single)
            switches.append("one-sample-background")
    total = policy.planned
    # Without transmission there is no transmitted child to split off.
    split_delta = options.split_delta and "no-transmission" not in switches
    settings = WaveSettings(max_depth=options.max_depth, rr_depth=options.rr_depth,
                            hide_emitters=options.hide_emitters,
                            deferred=options.shadows == "deferred",
                            hit_emitters="no-emitter-hits" not in switches,
                            sample_emitters="no-light-sampling" not in switches,
                            occlusion="no-occlusion" not in switches,
                            light_mis="no-light-mis" not in switches,
                            lobes=needs.lobe_kind if "no-mixed-lobes" in switches else "mixed",
                            refraction="no-transmission" not in switches,
                            whitted=whitted,
                            ambient=whitted and "ambient" in needs.classic_terms,
                            background=options.background,
                            split_delta=split_delta, cutoff=options.cutoff,
                            film_weights=weighs_samples(policy),
                            filtered_shadows=whitted and "straight-through" in needs.classic_terms)
    capacity = options.pool_capacity
    largest_wave = min(options.wave_size or capacity, capacity)
    pool = Pool.acquire(capacity, record_type(split_delta, settings.film_weights))
    report = Report(budget=budget, queued_wait=queued_wait, width=width, height=height, spp=spp,
                    samples_planned=total, policy=getattr(policy, "name", type(policy).__name__),
                    shadows=options.shadows, style=options.style,
                    split_delta=options.split_delta, specializations=switches,
                    threads=threads)

    def costs(kind):
        return planner_cost(key, kind, width * height)
    method, reason, filter_levels = reconstruct.plan(options.reconstruct, budget, width * height,
                                                     costs, gain.measured(key),
                                                     gain.measured_blur(key),
                                                     gain.measured_growth(key),
                                                     machine.cores_changed())
    kernel = reconstruct.film_kernel(film.rfilter())
    guided = method in reconstruct.GUIDED
    # What the planner reserves time for: the methods tried in turn, the
    # blur by the model of its cost on the film the budget is predicted to trace.
    reserved = reconstruct.fallbacks(options.reconstruct, method)
    if method == "blur" and deadline != math.inf:
        reserved = (reconstruct.blur_cost(budget, width * height, costs,
                                          gain.blur_spacing(key))[0],)
    needs_stats = getattr(policy, "needs_stats", False)
    stats = (PixelStats(width, height, film.crop_offset(), primary=guided)
             if guided or needs_stats else None)
    if needs_stats:
        policy.stats = stats
    planner = Planner(key, options.shadows, capacity, largest_wave, deadline,
                      whole_paths=getattr(policy, "whole_paths", False), pixels=width * height,
                      reconstruction=reserved,
                      filter_levels_left_out=reconstruct.LEVELS - filter_levels,
                      features=("" if stats is None else
                                "features" if stats.records_primary else "moments"),
                      expanded_splats=_expanded_splats(block, policy), splats=options.splats)

    # (measured by renders without a deadline, warm-up's among them: the
    # first measurement in a process compiles a kernel, which a short
    # budget would spend on it)
    lights = (choice_for(scene, sensor, measure=deadline == math.inf)
              if options.light_sampling == "measured" and settings.samples_lights else None)
    if lights is not None:
        report.light_shares = [float(share) for share in lights.shares]
    stages = WaveStages(scene, camera, policy, block, settings, stats, lights, key)
    policy.set_budget(budget, planner.subset.per_lane)

    #: Seconds this render's learnt waves took, and their models predicted.
    waves_took = waves_predicted = 0.0

    def finish_image():
        """Settle, develop, reconstruct: the image the render returns now
        (reconstruction gets the time left once the film is developed, and
        the pace of this render's waves against their models)."""
        settled, raw, weights = _settle_and_develop(scene, pool, stages)
        pace = min(MAX_PACE, max(1.0, waves_took / waves_predicted)) if waves_predicted else 1.0
        image, done = reconstruct.finish(options.reconstruct, method, reason, raw, weights,
                                         stats if guided else None,
                                         deadline - time.perf_counter(), costs, kernel,
                                         filter_levels, pace, next_rank / (width * height),
                                         gain.blur_spacing(key))
        return settled, raw, weights, image, done

    # With fewer samples than the film's pixels over those one sample
    # reaches, the film has holes: the check of each wave (0.3 ms at
    # 512x512) is not made.
    footprint = sample_footprint(film.rfilter())
    kernels = _KernelLog()
    next_rank = 0
    with _Interrupt() as interrupt, kernels:
        while not interrupt.requested:
            n_camera = min(capacity - pool.n_alive, policy.plan_births(next_rank) - next_rank)
            if pool.n_alive + n_camera == 0:
                break
            plan = planner.plan(pool.n_alive, n_camera, deadline - time.perf_counter(),
                                remaining=total - next_rank, next_rank=next_rank)
            if plan.lanes == 0:
                break
            kind = plan.kind
            recorded = frozen.recordings()
            t0 = time.perf_counter()
            if kind in WHOLE_PATHS:
                result = pool.trace_whole_paths(stages, plan.lanes, next_rank,
                                                policy.wave_ranks(next_rank, plan.lanes),
                                                kind == "paths-local")
            elif kind == "in_place":
                result = pool.advance_all(stages, plan.births, next_rank,
                                          policy.wave_ranks(next_rank, plan.births))
            else:
                slots, n_existing = _select(pool, policy, plan.lanes, plan.births, next_rank)
                births = len(slots) - n_existing
                result = pool.advance_slots(stages, slots, n_existing, next_rank,
                                            policy.wave_ranks(next_rank, births))
            if kind not in WHOLE_PATHS:
                cut, settled = _cut(scene, pool, stages)
                result.finished += cut
                result.shadow += settled
                report.paths_cut += cut
            dr.eval(*stages.outputs())
            dr.sync_thread()
            seconds = time.perf_counter() - t0
            # A wave that compiled a kernel or recorded a frozen wave took
            # longer than the next of its kind will: not a cost to learn.
            recorded = frozen.recordings() > recorded
            report.waves_recorded += recorded
            learnt = not kernels.compiled_since_last() and not recorded
            planner.observe(result.camera + result.bounce, result.finished)
            next_rank += result.camera
            _record_wave(report, result, seconds)
            if (planner.has_deadline and not planner.covered
                    and width * height / footprint <= next_rank < width * height):
                planner.covered = block_covers_film(block, width, height)
            paused = 0.0
            if pending_snapshots and time.perf_counter() - start >= pending_snapshots[0]:
                t_snap = time.perf_counter()
                at = t_snap - start
                while pending_snapshots and at >= pending_snapshots[0]:
                    pending_snapshots.pop(0)
                image = finish_image()[3]
                snapshots.append((at, np.array(image[..., :3], dtype=np.float32)))
                paused = time.perf_counter() - t_snap
                start += paused
                deadline += paused
            if progress is not None:
                progress(next_rank / total if deadline == math.inf
                         else min(1.0, (time.perf_counter() - start) / budget))
            if learnt:
                # The model learns the whole step, its bookkeeping after the
                # wave included (0.5-0.7 ms a wave on env-lit.xml), snapshots
                # excluded: it is the time the next plan must leave for.
                step = time.perf_counter() - t0 - paused
                model = planner.cost(kind)
                waves_took += step
                waves_predicted += model.predict(result.lanes)
                model.update(result.lanes, step)
        report.interrupted = interrupt.requested

        # Finish: settle deferred shadows still pending, then develop. Its
        # cost grows with the paths in flight and was reserved above.
        t_finish = time.perf_counter()
        report.paths_in_flight = pool.n_alive
        settled, raw, weights, image, done = finish_image()
        covered = coverage(weights)
        tensor = mi.TensorXf(image)
        dr.eval(tensor)
        dr.sync_thread()
        report.rays["shadow"] += settled
        report.shadows_pending = pool.pending_shadows()
        report.pixel_coverage = float(covered.mean())
        report.develop_time = time.perf_counter() - t_finish
        report.reconstruction, report.reconstruction_reason = done.method, done.reason
        report.reconstruction_time = done.seconds
        report.estimated_relmse = done.estimated_relmse
        warm = not kernels.compiled_since_last()
        if warm:
            _learn_reconstruction(planner, done, covered)
            # Every finish refines the model: without paths in flight, its
            # fixed term (settling, developing the film).
            planner.finish.update(report.paths_in_flight, report.develop_time - done.seconds)
    pool.release()
    report.samples_traced = next_rank
    report.completed = next_rank == total and pool.n_alive == 0
    report.cold = kernels.compiled
    report.largest_kernel = kernels.largest
    report.record_bytes = pool.record.slot_bytes()
    report.cost_model = costs_of(key, width * height)
    report.elapsed = time.perf_counter() - start
    return RenderOutput(tensor=tensor, report=report, coverage=covered, timeline=snapshots,
                        raw=raw, features=stats)


def _expanded_splats(block: mi.ImageBlock, policy) -> int:
    """For a policy of whole-path waves, the values that Dr.Jit's LLVM
    backend writes to splat a wave onto per-thread copies of the film (its
    values times the threads), where it makes such copies (a film of up to
    ``dr.expand_threshold()`` values); else 0."""
    values = dr.width(block.tensor().array)
    if not getattr(policy, "whole_paths", False) or values > dr.expand_threshold():
        return 0
    return values * dr.thread_count()


def _learn_reconstruction(planner: Planner, done, covered: np.ndarray) -> None:
    """What a render's reconstruction teaches the cost models (``covered``:
    the pixels with weight): the fill's cost only where there were holes
    and samples to fill them from;
    the filter's only where it filled none (Reconstruction.holes), and
    where it did, the model of that step; OIDN's not from a first call,
    which creates its device."""
    for ran, seconds in done.times.items():
        if ran == "fill":
            if covered.any() and not covered.all():
                planner.cost("fill").update(covered.size, seconds)
        elif ran != "none" and not (done.cold and ran == "oidn") and not (
                ran == "filter" and done.holes):
            planner.cost(ran).update(covered.size, seconds)


def _record_wave(report: Report, result, seconds: float) -> None:
    report.waves += 1
    report.wave_sizes.append(result.lanes)
    report.wave_times.append(seconds)
    report.rays["camera"] += result.camera
    report.rays["bounce"] += result.bounce
    report.rays["shadow"] += result.shadow
    report.dropped["non-finite throughput"] += result.broken
    report.dropped["non-finite radiance"] += result.spoiled
    report.paths_below_cutoff += result.weak


def _select(pool: Pool, policy, lanes: int, n_camera: int, next_rank: int):
    """Slots for a wave of ``lanes`` lanes: live records first, then free
    slots for camera samples; by the policy's priority when not all fit.
    Returns (slots, number of them holding live records).

    Keys are compared as float32 and ranked without sorting: the threshold
    is the ``lanes``-th largest key (a partial sort of integer keys, about
    twice as fast as of floats), and the records above it are taken in slot
    order. Ties at the threshold go to live records first (in slot order),
    then to camera samples (in rank order)."""
    alive = pool.alive_mask()
    if lanes >= pool.n_alive + n_camera:
        return (np.concatenate([np.flatnonzero(alive), np.flatnonzero(~alive)[:n_camera]]),
                pool.n_alive)
    rec = pool.records
    live = dr.select(rec.alive, _integer_keys(mi.Float(policy.priority(rec))), 0).numpy()
    keys = live
    if n_camera:
        camera = np.asarray(policy.camera_priority(
            np.arange(next_rank, next_rank + n_camera, dtype=np.int64)), np.float32)
        keys = np.concatenate([live, _integer_keys(mi.Float(camera)).numpy()])
    threshold = np.partition(keys, len(keys) - lanes)[len(keys) - lanes]
    chosen, ties = live > threshold, live == threshold
    take = lanes - np.count_nonzero(chosen) - np.count_nonzero(keys[pool.capacity:] > threshold)
    if take < np.count_nonzero(ties):
        ties[np.flatnonzero(ties)[take]:] = False  # the first ``take`` ties
    chosen |= ties
    live_slots = np.flatnonzero(chosen)  # slot order, for coherent gathers
    if len(live_slots) == lanes:
        return live_slots, lanes
    free_slots = np.flatnonzero(~alive)[:lanes - len(live_slots)]
    return np.concatenate([live_slots, free_slots]), len(live_slots)


def _integer_keys(key: mi.Float) -> mi.UInt32:
    """Float keys as integers in the same order, all above 0 (the key of a
    free slot): negative floats have their bits flipped, positive ones the
    sign bit set."""
    bits = dr.reinterpret_array(mi.UInt32, key)
    return dr.maximum(dr.select(bits >> 31 == 1, ~bits, bits | 0x80000000), 1)


def _cut(scene, pool: Pool, stages: WaveStages) -> tuple[int, int]:
    """End the paths the policy cuts, with the light they gathered (their
    pending shadow rays traced first, as at the deadline). Returns the
    number of paths cut and of shadow rays traced."""
    cut = stages.policy.cut(pool.records) if pool.n_alive else None
    if cut is None:
        return 0, 0
    slots = np.flatnonzero((pool.records.alive & cut).numpy())
    return len(slots), pool.end_paths(scene, stages, slots)


def _settle_and_develop(scene, pool: Pool, stages: WaveStages):
    """Trace the deferred shadow rays still pending (tracing them now is as
    unbiased as tracing them with the next bounce), then develop. Returns the
    shadow rays traced and what :func:`develop` returns."""
    settled = 0
    if pool.n_alive and stages.settings.deferred:
        settled = pool.settle_shadows(scene, pool.pending_slots(), stages.settings)
    return (settled, *develop(stages.camera.sensor.film(), stages.block, pool))


def develop(film: mi.Film, block: mi.ImageBlock, pool: Pool):
    """Normalise the film; paths still in flight count with what they have
    gathered so far (their camera sample was traced). Returns the image (H x
    W x C, float32; pixels without sample weight are 0) and the sample
    weight of each pixel (H x W)."""
    film.prepare([])
    film.put_block(block)
    weights = _weights(block, film)
    live_slots = dr.compress(pool.records.alive) if pool.n_alive else None
    if live_slots is not None and dr.width(live_slots):
        live = film.create_block()
        splat_paths(live, dr.gather(pool.record, pool.records, live_slots))
        film.put_block(live)
        weights += _weights(live, film)
    # (a view: the developed tensor is the render's own, and a copy costs
    # 0.24 ms at 512x512)
    return film.develop().numpy(), weights


def _weights(block: mi.ImageBlock, film: mi.Film) -> np.ndarray:
    """The sample weight ``block`` adds to each pixel of the film (H x W),
    read from the block: the film's raw bitmap, which holds the same sums,
    copies every channel (0.9 ms at 512x512)."""
    width, height = (int(v) for v in film.crop_size())
    return np.array(block_weight(block, width, height).numpy(), dtype=np.float32)


class _KernelLog:
    """Tells whether kernels were compiled (not found in a cache), so that
    compile time neither pollutes the cost model nor goes unreported, and
    how large the largest kernel launched was."""

    def __enter__(self):
        self._was_on = dr.flag(dr.JitFlag.KernelHistory)
        dr.kernel_history()  # drop older entries
        dr.set_flag(dr.JitFlag.KernelHistory, True)
        self.compiled = False
        #: IR operations of the largest kernel launched.
        self.largest = 0
        return self

    def compiled_since_last(self) -> bool:
        kernels = [e for e in dr.kernel_history() if e.get("type") == dr.KernelType.JIT]
        fresh = any(not e.get("cache_hit") and not e.get("cache_disk") for e in kernels)
        self.compiled |= fresh
        self.largest = max([self.largest] + [e.get("operation_count", 0) for e in kernels])
        return fresh

    def __exit__(self, *exc):
        self.compiled_since_last()
        dr.set_flag(dr.JitFlag.KernelHistory, self._was_on)
