"""Renders under a budget return a valid image, on time, and say what they did.
(Tight overshoot figures belong to the benchmark; the bounds here are loose.)"""

import math
import time

import drjit as dr
import mitsuba as mi
import numpy as np
import pytest

import timebound
from timebound.integrators.features import LUMINANCE

from conftest import shipped


@pytest.fixture(scope="module")
def scene():
    s = shipped("two-spheres.xml", res_x=64, res_y=48)
    timebound.warmup(s, pool_capacity=1 << 16)
    return s


@pytest.mark.parametrize("budget", [0.0, 0.01, 0.05])
def test_small_budget_returns_a_valid_image_on_time(scene, budget):
    result = timebound.render(scene, budget=budget, spp=256, pool_capacity=1 << 16)
    r = result.report
    assert result.image.shape == (48, 64, 3) and np.isfinite(result.image).all()
    assert r.elapsed < budget + 0.5
    assert not r.completed and r.samples_traced < r.samples_planned
    assert r.shadows_pending == 0  # deferred shadows are settled before develop


def _queued_kernel(rounds: int = 20) -> mi.Float:
    """A computation, launched (``dr.eval`` returns before it has run)."""
    x = dr.arange(mi.Float, 1 << 22)
    for _ in range(rounds):
        x = dr.sin(x) * 1.01 + dr.cos(x * 0.5)
    dr.eval(x)
    return x


def test_work_queued_before_the_call_is_finished_off_the_clock(scene):
    _queued_kernel()
    dr.sync_thread()      # (compiled; its next run is its own time)
    t0 = time.perf_counter()
    _queued_kernel()
    dr.sync_thread()
    rounds = 20 * math.ceil(0.2 / (time.perf_counter() - t0))   # about 0.2 s
    _queued_kernel(rounds)
    dr.sync_thread()
    t0 = time.perf_counter()
    _queued_kernel(rounds)
    dr.sync_thread()
    alone = time.perf_counter() - t0
    _queued_kernel(rounds)
    r = timebound.render(scene, budget=0.05, spp=256, pool_capacity=1 << 16).report
    # The render waited for the queued kernel, then had its whole budget:
    # behind it, its waves would have started past the deadline.
    assert r.queued_wait >= 0.5 * alone > 0.05
    assert r.samples_traced > 0 and r.elapsed < 0.05 + 0.5


def test_budget_zero_traces_nothing(scene):
    result = timebound.render(scene, budget=0.0, spp=4, pool_capacity=1 << 16)
    assert result.report.samples_traced == 0 and result.report.waves == 0
    assert np.all(result.image == 0)


def test_infinite_budget_completes(scene):
    result = timebound.render(scene, budget=math.inf, spp=1, pool_capacity=1 << 16)
    assert result.report.completed and result.report.overshoot == 0


def test_longer_budget_traces_more(scene):
    short = timebound.render(scene, budget=0.05, spp=512, pool_capacity=1 << 16).report
    long = timebound.render(scene, budget=0.4, spp=512, pool_capacity=1 << 16).report
    assert long.samples_traced > short.samples_traced
    assert long.rays_total > short.rays_total


def _interrupt_after_first_wave():
    import os
    import signal
    sent = []

    def progress(_fraction):
        if not sent:
            sent.append(True)
            os.kill(os.getpid(), signal.SIGINT)
    return progress


def test_ctrl_c_returns_the_partial_image_with_holes_filled(scene):
    """Ctrl-C after the first wave of 256 camera samples (a twelfth of one
    pass): the render stops after that wave and returns what it has; the
    coverage map says which pixels were traced, the others are filled from
    them, not left black."""
    result = timebound.render(scene, spp=64, pool_capacity=1 << 16, wave_size=256,
                              progress=_interrupt_after_first_wave())
    r = result.report
    assert r.interrupted and not r.completed and r.waves == 1 and r.samples_traced == 256
    covered = result.coverage
    assert covered.shape == (48, 64) and covered.dtype == bool
    assert 0 < covered.mean() < 1
    assert r.pixel_coverage == pytest.approx(covered.mean())
    floor = result.image[42:, :].mean(axis=2)  # the lit floor, in front of the spheres
    holes = ~covered[42:, :]
    assert holes.any() and (floor[holes] > 0).all()


@pytest.mark.parametrize("shape", [(9, 13), (1, 9), (7, 1), (64, 48)])
def test_fill_keeps_traced_pixels_and_fills_holes(shape):
    from timebound.film import pull_push
    rng = np.random.default_rng(0)
    image = rng.random(shape + (3,)).astype(np.float32)
    weights = (rng.random(shape) < 0.2).astype(np.float32) * rng.random(shape).astype(np.float32)
    weights[0, 0] = 1
    filled = pull_push(image * (weights > 0)[..., None], weights)
    assert filled.shape == image.shape and filled.dtype == np.float32
    assert np.array_equal(filled[weights > 0], (image * (weights > 0)[..., None])[weights > 0])
    assert np.all(filled[weights == 0] > 0)
    flat = pull_push(np.where(weights[..., None] > 0, 0.25, 0).astype(np.float32), weights)
    assert np.allclose(flat, 0.25)


def _upsampled_bilinearly(coarse, height, width):
    """A level of the pyramid at the pixels of the one below: each cell's
    centre sits between its 2x2 pixels (edges clamped)."""
    def taps(n, cells):
        position = np.clip((np.arange(n) - 0.5) / 2, 0, cells - 1)
        low = np.floor(position).astype(int)
        return low, np.minimum(low + 1, cells - 1), position - low
    y0, y1, fy = taps(height, coarse.shape[0])
    x0, x1, fx = taps(width, coarse.shape[1])
    fx = fx[None, :, None]
    rows = [coarse[y][:, x0] * (1 - fx) + coarse[y][:, x1] * fx for y in (y0, y1)]
    return rows[0] * (1 - fy)[:, None, None] + rows[1] * fy[:, None, None]


def _upsampled_by_block(coarse, height, width):
    return np.repeat(np.repeat(coarse, 2, 0), 2, 1)[:height, :width]


def _pull_push_reference(image, weights, cap=None, upsampled=_upsampled_bilinearly):
    """Pull-push as Gortler et al. state it, level by level in numpy: 2x2
    sums of colour times weight and of weight (odd sizes padded with empty
    pixels), each weight clamped to 1 with its colour; on the way back up,
    each level's empty share taken from the level above, ``upsampled``. RGB
    of traced pixels scaled to luminance ``cap`` at most as they are read."""
    covered = (weights > 0).astype(np.float64)
    colour = image.astype(np.float64) * covered[..., None]
    if cap is not None:
        luminance = colour[..., :3] @ LUMINANCE
        colour[..., :3] *= np.minimum(1.0, cap / np.maximum(luminance, 1e-30))[..., None]
    levels = [(colour, covered)]
    while max(levels[-1][1].shape) > 1:
        c, w = levels[-1]
        h, wd = w.shape
        c = np.pad(c, ((0, h % 2), (0, wd % 2), (0, 0)))
        w = np.pad(w, ((0, h % 2), (0, wd % 2)))
        sum_c = c[0::2, 0::2] + c[1::2, 0::2] + c[0::2, 1::2] + c[1::2, 1::2]
        sum_w = w[0::2, 0::2] + w[1::2, 0::2] + w[0::2, 1::2] + w[1::2, 1::2]
        clamped = np.minimum(sum_w, 1.0)
        levels.append((sum_c * (clamped / np.maximum(sum_w, 1e-30))[..., None], clamped))
    c, w = levels[-1]
    filled = c / w[..., None]
    for c, w in reversed(levels[:-1]):
        filled = upsampled(filled, *w.shape) * (1 - w)[..., None] + c
    return np.where(covered[..., None] > 0, image, filled)


@pytest.mark.parametrize("shape, channels", [((37, 53), 4), ((64, 1), 1), ((5, 130), 5), ((1, 1), 3)])
def test_fill_is_the_pull_push_of_its_definition(shape, channels):
    """The Dr.Jit pyramid agrees with the numpy one of the definition, to
    float32's rounding, plain and capped at the upper quartile of the
    traced pixels' luminance, on films of odd sizes and any channel count."""
    from timebound.film import FILL_CAP_QUANTILE, pull_push
    rng = np.random.default_rng(7)
    for share in (0.02, 0.3, 0.9):
        weights = ((rng.random(shape) < share) * rng.random(shape)).astype(np.float32)
        weights.flat[-1] = 0.5
        image = (rng.random(shape + (channels,)) ** 4 * 10).astype(np.float32)
        image *= (weights > 0)[..., None]
        assert np.allclose(pull_push(image, weights), _pull_push_reference(image, weights),
                           rtol=1e-5, atol=1e-6)
        if channels >= 3:
            traced = image[weights > 0][:, :3] @ LUMINANCE
            cap = np.sort(traced)[int(FILL_CAP_QUANTILE * (traced.size - 1))]
            assert np.allclose(pull_push(image, weights, capped=True),
                               _pull_push_reference(image, weights, cap), rtol=1e-5, atol=1e-6)


def test_fill_interpolates_between_the_cells_of_the_pyramid():
    """On a smooth image sampled every fourth pixel, the holes come out
    closer to it than with each hole given its block's colour: the push
    interpolates the level above instead of copying it."""
    from timebound.film import pull_push
    y, x = np.mgrid[0:64, 0:64].astype(np.float32)
    image = np.repeat((1.0 + np.sin(x / 9.0) * np.cos(y / 7.0))[..., None], 3, axis=2)
    weights = np.zeros((64, 64), np.float32)
    weights[1::4, 1::4] = 1.0
    holes = weights == 0
    sparse = image * weights[..., None]

    def error(filled):
        return float(np.mean(np.abs(filled - image)[holes]))
    blocks = error(_pull_push_reference(sparse, weights, upsampled=_upsampled_by_block))
    assert error(pull_push(sparse, weights)) < 0.5 * blocks


def test_timeline_keeps_snapshots_off_the_clock(scene):
    """A snapshot at each time asked for, their own time off the clock.
    (Waves of at most 16K lanes, a few milliseconds each, so that no wave
    spans two of the times: with 64K, one run had its first snapshot only
    at 0.16 s.)"""
    result = timebound.render(scene, budget=0.3, spp=4096, pool_capacity=1 << 14,
                              timeline=[0.05, 0.1, 0.2])
    assert not result.report.completed       # (the budget binds)
    times = [t for t, _ in result.timeline]
    assert len(times) == 3 and times == sorted(times)
    assert all(t >= asked for t, asked in zip(times, [0.05, 0.1, 0.2]))
    for _, image in result.timeline:
        assert image.shape == (48, 64, 3) and np.isfinite(image).all() and image.mean() > 0
    assert result.report.elapsed < 0.3 + 0.5
    with pytest.raises(ValueError, match="timeline"):
        timebound.render(scene, budget=0.1, timeline=[-1])


def test_an_overrun_of_long_waves_leaves_short_ones_their_room():
    """A spread of 10 ms (learnt on waves of 100 ms) would leave a 20 ms
    budget no wave at twice its value; the margin of a wave is at most the
    largest overrun a measurement teaches, OUTLIER times its prediction,
    and the lanes that fit are those whose cautious prediction fits."""
    from timebound.costmodel import OUTLIER, LinearCost
    model = LinearCost(fixed=1e-3, per_lane=1e-6, spread=0.010, samples=10)
    lanes = model.lanes_within(0.020)
    assert lanes == int((0.020 / (0.05 + OUTLIER) - 1e-3) / 1e-6)
    assert model.upper(lanes) <= 0.020 < model.upper(lanes + 100)
    big = model.lanes_within(0.5)            # long waves keep twice the spread
    assert big == int(((0.5 - 0.020) / 1.05 - 1e-3) / 1e-6)
    assert model.upper(big) == pytest.approx(model.predict(big) * 1.05 + 0.020)


def test_one_slow_wave_does_not_set_the_cost_model_but_a_lasting_slowdown_does():
    from timebound.costmodel import OUTLIER, LinearCost
    model = LinearCost(fixed=1e-4, per_lane=1e-6)
    for _ in range(6):
        model.update(1000, 1.1e-3)
    usual = model.predict(1000)
    model.update(1000, 10 * usual)            # one wave descheduled
    assert model.predict(1000) < OUTLIER * usual
    assert model.peak > 8 * usual             # what a step run once must allow for
    for _ in range(8):
        model.update(1000, 2 * usual)         # the machine got slower
    assert model.predict(1000) > 1.9 * usual


def test_cost_model_learns_both_terms_from_waves_of_mixed_sizes():
    """From the prior, waves of a render's sizes (probes, large waves, the
    small ones near the deadline) on a machine whose step costs 0.8 ms plus
    0.31 us a lane: the model's predictions come to the truth at every
    size, the small waves' included (a fixed cost driven to 0 by the first
    probe, and never learnt again, predicted here a 600-lane wave at 0.4
    of its time and a 30000-lane one at twice its time)."""
    from timebound.costmodel import default_path_cost
    def truth(lanes):
        return 0.8e-3 + 3.1e-7 * lanes
    model = default_path_cost()
    for lanes in [4096, 16384, 65536] + [30000, 14000, 5000, 1500, 600] * 30:
        model.update(lanes, truth(lanes))
    for lanes in (600, 1500, 5000, 30000, 65536):
        assert model.predict(lanes) == pytest.approx(truth(lanes), rel=0.02)
    # Waves of one size leave the prediction at that size right.
    model.update(600, 2 * truth(600))
    for _ in range(30):
        model.update(20000, truth(20000))
    assert model.predict(20000) == pytest.approx(truth(20000), rel=1e-3)


@pytest.mark.parametrize("share", [0.4, 0.1])     # whole arrays; traced pixels alone
def test_capped_fill_keeps_bright_samples_from_painting_dark_holes(share):
    """A dim wall (0.05) beside a bright panel (2.0, an eighth of the
    image), seen through one sample in each of ``share`` of the pixels, a
    tenth of the wall's outliers of 20x its value: plain pull-push spreads
    the outliers and the panel over the wall's holes and scores worse by
    relMSE than holes left black; the capped fill scores better than both,
    and no hole comes out brighter than the upper quartile of the traced
    pixels."""
    from timebound import metrics
    from timebound.film import pull_push
    rng = np.random.default_rng(4)
    truth = np.full((64, 64, 3), 0.05, np.float32)
    truth[:, 56:] = 2.0
    outlier = rng.random((64, 64)) < 0.1
    samples = truth * np.where(outlier, 20.0, 1.0)[..., None]
    samples[:, 56:] = 2.0
    covered = rng.random((64, 64)) < share
    raw = np.where(covered[..., None], samples, 0.0).astype(np.float32)
    weights = covered.astype(np.float32)
    capped, plain = pull_push(raw, weights, capped=True), pull_push(raw, weights)
    assert np.array_equal(capped[covered], raw[covered])
    errors = {name: metrics.relmse(image, truth)
              for name, image in (("black", raw), ("plain", plain), ("capped", capped))}
    assert errors["plain"] > errors["black"] > errors["capped"], errors
    luminance = capped @ LUMINANCE
    cap = np.quantile(luminance[covered], 0.75)
    assert luminance[~covered].max() <= cap * (1 + 1e-5)


def test_the_fills_warm_up_takes_every_way_of_pull_push(monkeypatch):
    """Capped and plain: each first call in a process loads its kernels,
    which a render's budget must not pay."""
    from timebound import film
    seen = set()
    plain = film.pull_push

    def recorded(image, weights, capped=False):
        seen.add((capped, image.shape, bool((weights > 0).any() and not (weights > 0).all())))
        return plain(image, weights, capped)
    monkeypatch.setattr(film, "pull_push", recorded)
    film.warm_up(20, 30, 4)
    assert seen == {(capped, (20, 30, 4), True) for capped in (True, False)}


def test_whole_path_waves_splat_with_atomics_where_that_fits_more_lanes():
    """Under a deadline, a wave of whole paths is of the kind whose model
    fits more lanes in the time left: "paths-local" (atomic splats) where
    copying the film for each thread would cost more than the atomics, as
    in a short render, "paths" in a long one; never "paths-local" on a film
    that Dr.Jit does not copy (``expanded_splats`` 0) or whose copies cost
    less than LOCAL_MIN_SAVING. The local model,
    unmeasured, is the other less the copies, at LOCAL_PER_LANE a lane."""
    from timebound import planner as P
    key = "splat-kinds"
    try:
        expanded = P.cost(key, "paths")
        expanded.fixed, expanded.per_lane, expanded.samples = 3e-3, 4e-7, 5
        planner = P.Planner(key, "deferred", 1 << 20, 1 << 20, deadline=1.0, whole_paths=True,
                            pixels=1 << 18, reconstruction="none", expanded_splats=1 << 21)
        local = planner.paths_local
        assert local.fixed == pytest.approx(3e-3 - P.EXPAND_COST * (1 << 21))
        assert local.per_lane == pytest.approx(P.LOCAL_PER_LANE * 4e-7)
        local.samples = 5
        assert planner.plan(0, 1 << 20, 0.008, remaining=1 << 30).kind == "paths-local"
        assert planner.plan(0, 1 << 20, 0.5, remaining=1 << 30).kind == "paths"
        plain = P.Planner(key, "deferred", 1 << 20, 1 << 20, deadline=1.0, whole_paths=True,
                          pixels=1 << 18, reconstruction="none")
        assert plain.paths_local is None
        assert plain.plan(0, 1 << 20, 0.008, remaining=1 << 30).kind == "paths"
        small = P.Planner(key, "deferred", 1 << 20, 1 << 20, deadline=1.0, whole_paths=True,
                          pixels=1 << 14, reconstruction="none", expanded_splats=1 << 17)
        assert small.paths_local is None        # copies of 0.1 ms: not worth a choice
    finally:
        P.forget(key)


@pytest.mark.parametrize("rfilter", ["box", "gaussian"])
def test_develop_reads_the_film_weights_that_the_film_holds(rfilter):
    """develop's per-pixel sample weight, read from the blocks (the render's
    and that of paths still in flight), is what the film's raw bitmap holds
    after both were put into it, with a filter that spreads samples over
    the border or not."""
    import drjit as dr
    import mitsuba as mi
    from timebound.integrators.records import record_type
    from timebound.integrators.wave import splat_paths
    from timebound.pool import Pool
    from timebound.scheduler import develop
    film = mi.load_dict({"type": "hdrfilm", "width": 12, "height": 10,
                         "rfilter": {"type": rfilter}})
    film.prepare([])
    block = film.create_block()
    rng = np.random.default_rng(2)
    pool = Pool.acquire(64, record_type(False, False))
    try:
        records = pool.records
        n = 40
        records.pos = mi.Point2f(rng.random(64) * 12, rng.random(64) * 10)
        records.L = mi.Color3f(rng.random((3, 64)))
        records.valid = mi.Bool(np.ones(64, bool))
        splat_paths(block, dr.gather(type(records), records, dr.arange(mi.UInt32, n)))
        records.alive = mi.Bool(np.arange(64) >= n)       # the rest in flight
        pool.n_alive = 64 - n
        image, weights = develop(film, block, pool)
        expected = np.array(film.bitmap(raw=True), copy=False)[..., -1]
        assert weights.shape == (10, 12) and (weights > 0).any()
        assert np.array_equal(weights, expected)
    finally:
        pool.release()
