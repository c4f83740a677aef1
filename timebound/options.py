"""Render options: one validated record shared by the plugin, the Python API
and the command line, so that every entry point refuses the same bad values
with the same message."""

from __future__ import annotations

import math
from dataclasses import dataclass, fields, replace

SHADOW_MODES = ("deferred", "immediate")
SPLATS = ("auto", "expanded", "local")
STYLES = ("path", "whitted")
LIGHT_SAMPLING = ("measured", "scene")
DEFAULT_POOL_CAPACITY = 1 << 19


@dataclass(frozen=True)
class RenderOptions:
    """Everything the ``timebound`` integrator accepts.

    ``budget`` is wall-clock seconds from the call of ``render()`` to its
    return (``None``: no deadline, trace every planned sample). ``spp`` is the
    most samples per pixel the render plans; a budget may cut it short.
    ``max_depth``, ``rr_depth`` and ``hide_emitters`` mean what they mean for
    Mitsuba's ``path``. ``wave_size`` is a hint for the largest wave (``None``:
    the whole pool); ``pool_capacity`` bounds the number of ray records alive
    at once, and with it the memory. ``specialize``: let the analysis of the
    scene turn off work it cannot use (exact; see :mod:`timebound.analysis`):
    True (every switch), False (none) or the names of the switches allowed
    (a sequence, or a comma-separated string), so that each can be measured.
    ``style``: ``"path"`` (what Mitsuba's ``path`` converges to) or
    ``"whitted"`` (the classic look: light from the emitters at every hit,
    rays only through mirror and transmission, no diffuse interreflection,
    plus the classic BSDF's ambient term; how Tachyon and the SPD renderers
    draw their scenes). ``background``: an RGB colour that rays missing
    everything return in the ``whitted`` style (Tachyon's and NFF's
    ``BACKGROUND``; it lights nothing), on top of any environment emitter;
    ``None``: none. ``split_delta``: at a hit, trace both the mirror and the
    transmitted child instead of one at random (the same image, less noise
    where mirrors and glass meet; :mod:`timebound.integrators.split`).
    ``cutoff``: end a path once its throughput (the largest share of what
    it brings that reaches the pixel) falls below this, as classic ray
    tracers stop weak rays; an approximation, biased (darker), off at 0.
    ``threads``: Dr.Jit's threads for the render; ``None``: the cores that
    other processes leave free, measured before each render
    (:mod:`timebound.machine`). ``splats``: how a wave of whole paths adds
    its samples to the film: ``"expanded"`` (onto a copy of the film for
    each thread, summed after the wave: Dr.Jit's way on films of up to
    ``dr.expand_threshold()`` values), ``"local"`` (atomic adds, pre-reduced
    within each packet: less a wave, more a sample), ``"auto"`` (under a
    deadline, on a film whose copies cost LOCAL_MIN_SAVING a wave or more,
    the one whose cost model fits more samples in the time left; else
    expanded; see :data:`timebound.planner.EXPAND_COST`).
    ``light_sampling``: how a vertex chooses the emitter it samples:
    ``"measured"`` (by shares measured on the scene so that the direct light
    the camera sees is least noisy, a share of the scene's own choice kept;
    :mod:`timebound.integrators.lights`) or ``"scene"`` (the scene's own, by
    each emitter's ``sampling_weight``, as Mitsuba's ``path``). Both converge
    to the same image.
    """

    budget: float | None = None
    spp: int | None = None
    seed: int = 0
    max_depth: int = -1
    rr_depth: int = 5
    hide_emitters: bool = False
    shadows: str = "deferred"
    policy: object = "paths"
    wave_size: int | None = None
    pool_capacity: int = DEFAULT_POOL_CAPACITY
    specialize: bool | tuple = True
    reconstruct: str = "auto"
    style: str = "path"
    background: tuple | None = None
    split_delta: bool = False
    cutoff: float = 0.0
    threads: int | None = None
    splats: str = "auto"
    light_sampling: str = "measured"

    def __post_init__(self):
        _check_budget(self.budget)
        if isinstance(self.budget, int) and not isinstance(self.budget, bool):
            object.__setattr__(self, "budget", float(self.budget))  # seconds, always a float
        _check_int("spp", self.spp, minimum=1, optional=True)
        _check_int("seed", self.seed, minimum=0)
        _check_int("max_depth", self.max_depth, minimum=-1)
        _check_int("rr_depth", self.rr_depth, minimum=1)
        from .analysis import SWITCHES, allowed_switches
        allowed = allowed_switches(self.specialize)
        # Every switch or none: a boolean, as given; else the tuple of them.
        object.__setattr__(self, "specialize", True if allowed == SWITCHES else allowed or False)
        for name in ("hide_emitters", "split_delta"):
            if not isinstance(getattr(self, name), bool):
                raise ValueError(f"{name}: expected true or false, got {getattr(self, name)!r}")
        if self.shadows not in SHADOW_MODES:
            raise ValueError(f"shadows: expected one of {', '.join(SHADOW_MODES)}, "
                             f"got {self.shadows!r}")
        if self.splats not in SPLATS:
            raise ValueError(f"splats: expected one of {', '.join(SPLATS)}, got {self.splats!r}")
        if self.light_sampling not in LIGHT_SAMPLING:
            raise ValueError(f"light_sampling: expected one of {', '.join(LIGHT_SAMPLING)}, "
                             f"got {self.light_sampling!r}")
        if self.style not in STYLES:
            raise ValueError(f"style: expected one of {', '.join(STYLES)}, got {self.style!r}")
        object.__setattr__(self, "background", _colour("background", self.background))
        if self.background is not None and self.style != "whitted":
            raise ValueError("background: only the whitted style has a background (a path "
                             "tracer's misses see the scene's environment emitter)")
        from .reconstruct import METHODS
        if self.reconstruct not in METHODS:
            raise ValueError(f"reconstruct: expected one of {', '.join(METHODS)}, "
                             f"got {self.reconstruct!r}")
        if (isinstance(self.cutoff, bool) or not isinstance(self.cutoff, (int, float))
                or not (0.0 <= self.cutoff < 1.0)):
            raise ValueError(f"cutoff: expected a throughput in [0, 1) (0: off), "
                             f"got {self.cutoff!r}")
        object.__setattr__(self, "cutoff", float(self.cutoff))
        _check_int("wave_size", self.wave_size, minimum=1, optional=True)
        _check_int("threads", self.threads, minimum=1, optional=True)
        _check_int("pool_capacity", self.pool_capacity, minimum=1)
        from .policies import resolve_policy
        resolve_policy(self.policy)  # raises ValueError naming the accepted policies

    def updated(self, **changes) -> "RenderOptions":
        """A copy with the given fields changed (``None`` values are ignored)."""
        return replace(self, **{k: v for k, v in changes.items() if v is not None})

    @classmethod
    def names(cls) -> tuple[str, ...]:
        return tuple(f.name for f in fields(cls))


def _check_budget(budget):
    if budget is None:
        return
    if isinstance(budget, bool) or not isinstance(budget, (int, float)):
        raise ValueError(f"budget: expected seconds as a number >= 0 (or none for no "
                         f"deadline), got {budget!r}")
    if math.isnan(budget) or budget < 0:
        raise ValueError(f"budget: expected seconds as a number >= 0 (or none for no "
                         f"deadline), got {budget!r}")


def _check_int(name, value, minimum, optional=False):
    if value is None and optional:
        return
    if isinstance(value, bool) or not isinstance(value, int):
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")
    if value < minimum:
        raise ValueError(f"{name}: expected an integer >= {minimum}, got {value!r}")


def _colour(name, value):
    """None, or three finite numbers >= 0 as a tuple of floats (from a
    sequence or a Mitsuba colour)."""
    if value is None:
        return None
    try:
        rgb = tuple(float(c) for c in value)
    except (TypeError, ValueError):
        rgb = ()
    if len(rgb) != 3 or not all(math.isfinite(c) and c >= 0 for c in rgb):
        raise ValueError(f"{name}: expected an RGB colour of three finite numbers >= 0, "
                         f"got {value!r}")
    return rgb
