"""Whole-path waves replayed rather than traced anew.

A whole-path wave (the ``paths`` policy) builds the same graph every time for
one render's configuration; only its arrays change. Building it is a fixed
cost of every wave, which decides short budgets: on ``sc98.dat`` the Python
that traces a wave's graph took 3.3 ms and Dr.Jit's assembly of its kernel
1.4 ms, on ``two-spheres.xml`` 1.0 and 0.6 ms. ``dr.freeze`` records a
wave's kernels once and replays them on the next wave's arrays.

A recording depends on three things: the wave's key
(:meth:`timebound.scheduler.WaveStages.frozen_key`: everything the graph
holds as a constant, such as the settings, the film's size, the kinds of the
scene's objects), Dr.Jit's thread count, and the arrays its kernels read,
every one of which is passed in
(:meth:`~timebound.scheduler.WaveStages.frozen_arrays`). A new key
records anew (another film, scene, or policy); stages without a key (a
policy's own ``camera_sample``) trace each wave as before. Dr.Jit also records
anew when the sizes of the arrays coincide differently (a wave of exactly
one pass has the size of the policy's tables); up to RECORDINGS recordings
are kept, the least recently used dropped first.

The recording holds no reference to the render: the stages being recorded
are reached through ``_recording``, which the call sets and clears. A
key names its scene by :func:`timebound.identity.scene_key`, which holds
the scene until no one else refers to it.
"""

from __future__ import annotations

import gc

import drjit as dr
import mitsuba as mi

#: Replay whole-path waves (False: trace every wave, as an unfrozen render;
#: for comparisons, the images are the same).
ENABLED = True
#: Recordings kept for the process (one or a few per scene and film).
RECORDINGS = 32

_recording: list = []
#: Keys (less their scene's number) whose recording Dr.Jit refused, with
#: its reason: the waves of every scene with that key are traced.
refused: dict = {}
#: Keys recorded at least once.
_recorded: set = set()


class _Key:
    """A wave's key as the one Python value of a frozen call: equal keys
    replay the same recording."""

    __slots__ = ("value",)

    def __init__(self, value: tuple):
        self.value = value

    def __hash__(self):
        return hash(self.value)

    def __eq__(self, other):
        return isinstance(other, _Key) and other.value == self.value


def _arrays(key: _Key, rank: mi.UInt32):
    return _recording[-1].frozen_arrays()


def _recorded_wave(rank: mi.UInt32):
    return _wave(_recording[-1], rank)


# (Dr.Jit compares the globals that a frozen function names between calls:
# this one names a function only, never the stages of a render.)
@dr.freeze(state_fn=_arrays, limit=RECORDINGS, warn_after=4 * RECORDINGS)
def _frozen_wave(key: _Key, rank: mi.UInt32):
    return _recorded_wave(rank)


def _wave(stages, rank: mi.UInt32):
    out, bounces, counts = stages.paths(stages.spawn(rank))
    stages.splat(out)
    return bounces, counts


def paths_wave(stages, rank: mi.UInt32, local_splats: bool = False) -> tuple:
    """The camera samples of these ranks traced to the end of their paths
    and splatted (``stages``: a WaveStages); returns the bounce rays and
    the counts of each lane, not yet evaluated. ``local_splats``: whether
    the caller has the splats traced with atomics (a recording of its own)."""
    graph = stages.frozen_key() if ENABLED else None
    # (A refusal holds for every scene of the same kinds and settings.)
    if graph is None or graph[1:] in refused:
        return _wave(stages, rank)
    # A recording replayed on more threads than it was made on writes out
    # of bounds (a segmentation fault): one recording per thread count, read
    # at every wave (the count follows the free cores between renders).
    key = (*graph, dr.thread_count(), local_splats)
    dr.eval(rank)
    # Until a key has recorded once, what the wave writes is kept: a
    # recording that Dr.Jit refuses has run part of the wave by then.
    saved = stages.save_outputs() if key not in _recorded else None
    _recording.append(stages)
    # Python's cyclic collector, run inside a recording, may destroy scene
    # objects of earlier renders, which Dr.Jit aborts on.
    collecting = gc.isenabled()
    gc.disable()
    try:
        result = _frozen_wave(_Key(key), rank)
    except RuntimeError as error:
        if "record()" not in str(error):
            raise
        # A scene object that does not give Dr.Jit every array it holds
        # (Mitsuba's thinlens sensor: its aperture radius): the wave is
        # undone and traced, and so are the key's later waves.
        refused[graph[1:]] = str(error.__cause__ or error).splitlines()[0]
        stages.restore_outputs(saved)
        return _wave(stages, rank)
    finally:
        _recording.pop()
        if collecting:
            gc.enable()
    _recorded.add(key)
    return result


def recordings() -> int:
    """How many times a frozen wave was recorded in this process."""
    return _frozen_wave.n_recordings
