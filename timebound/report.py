"""What a render did, for the user and for benchmarks."""

from __future__ import annotations

import json
import math
from dataclasses import asdict, dataclass, field


@dataclass
class Report:
    """Budget and time (seconds), work done, and whether it finished.

    ``pixel_coverage`` is the share of pixels that got sample weight (the
    others were filled from their neighbours). ``elapsed`` runs from the
    call of ``render()`` to its return, less ``queued_wait``; ``overshoot``
    is ``max(0, elapsed - budget)``. ``completed`` is true when every planned
    camera sample was traced to the end of its path and no shadow ray is left
    pending. ``cold`` is true when this render compiled kernels (the first in a
    process pays about a quarter of a second; :func:`timebound.warmup` pays it
    ahead).
    """

    budget: float | None
    elapsed: float = 0.0
    #: Seconds spent, before the clock started, finishing the Dr.Jit work
    #: queued before the call (kernels still running, or scheduled).
    queued_wait: float = 0.0
    completed: bool = False
    cold: bool = False
    interrupted: bool = False
    waves: int = 0
    #: Whole-path waves that recorded their kernels for later waves to
    #: replay (:mod:`timebound.frozen`) rather than replaying a recording.
    waves_recorded: int = 0
    wave_sizes: list = field(default_factory=list)
    wave_times: list = field(default_factory=list)
    rays: dict = field(default_factory=lambda: {"camera": 0, "bounce": 0, "shadow": 0})
    samples_planned: int = 0
    samples_traced: int = 0
    pixel_coverage: float = 0.0
    #: Paths the kernels' guards stopped, by reason (never silently hidden).
    dropped: dict = field(default_factory=lambda: {"non-finite throughput": 0,
                                                   "non-finite radiance": 0})
    #: Paths the policy ended early (``deadline``: their share ran out).
    paths_cut: int = 0
    #: Paths ended because their throughput fell below ``cutoff`` (an
    #: approximation: the image is biased where this is not 0).
    paths_below_cutoff: int = 0
    paths_in_flight: int = 0
    shadows_pending: int = 0
    width: int = 0
    height: int = 0
    spp: int = 0
    policy: str = ""
    shadows: str = ""
    style: str = ""
    split_delta: bool = False
    #: Dr.Jit threads the render ran on (timebound.machine).
    threads: int = 0
    specializations: list = field(default_factory=list)
    #: The share of emitter samples each of the scene's emitters took, in
    #: the order of ``scene.emitters()``, where measured shares replaced the
    #: scene's own choice (``light_sampling``); else None.
    light_shares: list | None = None
    #: IR operations of the largest kernel the render launched, and bytes of
    #: one pool slot of its records: what specialisation shrinks.
    largest_kernel: int = 0
    record_bytes: int = 0
    cost_model: dict = field(default_factory=dict)
    develop_time: float = 0.0
    #: How the samples became the image (timebound.reconstruct): the method
    #: used, why, its seconds (inside develop_time), and the relMSE the raw
    #: image's noise was estimated to have (None where not estimated).
    reconstruction: str = ""
    reconstruction_reason: str = ""
    reconstruction_time: float = 0.0
    estimated_relmse: float | None = None

    @property
    def overshoot(self) -> float:
        if self.budget is None or math.isinf(self.budget):
            return 0.0
        return max(0.0, self.elapsed - self.budget)

    @property
    def rays_total(self) -> int:
        return sum(self.rays.values())

    def to_dict(self) -> dict:
        d = asdict(self)
        d["overshoot"] = self.overshoot
        return d

    def to_json(self) -> str:
        return json.dumps(self.to_dict(), indent=2)

    def summary(self) -> str:
        budget = "none" if self.budget is None else f"{self.budget:.3f} s"
        return (f"{self.width}x{self.height}, budget {budget}, elapsed {self.elapsed:.3f} s"
                f" (overshoot {self.overshoot * 1e3:.1f} ms), {self.waves} waves, "
                f"{self.samples_traced}/{self.samples_planned} camera samples, rays: "
                + ", ".join(f"{k} {v}" for k, v in self.rays.items())
                + (", completed" if self.completed else ", cut by the deadline")
                + (f", reconstruction {self.reconstruction}" if self.reconstruction else "")
                + (", cold kernels" if self.cold else ""))
