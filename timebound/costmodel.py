"""Online model of what a wave costs: ``seconds = fixed + per_lane * lanes``.

Fitted by least squares with exponential forgetting over the waves a
scheduler has timed, one model per kind of wave (in place or on a subset of
slots), so that a render predicts the next wave from the ones before it. The
models live for the process: a second render of the same scene starts from
what the first one measured.
"""

from __future__ import annotations

import math
from dataclasses import dataclass


@dataclass
class LinearCost:
    fixed: float
    per_lane: float
    forget: float = 0.7
    samples: int = 0
    # Weighted sums of 1, n, n^2, t, n*t and the spread of residuals.
    _s: tuple = (0.0, 0.0, 0.0, 0.0, 0.0)
    spread: float = 0.0

    def predict(self, lanes: int) -> float:
        return self.fixed + self.per_lane * lanes

    def upper(self, lanes: int) -> float:
        """A cautious prediction: the model plus its recent misfit."""
        return self.predict(lanes) * 1.05 + 2.0 * self.spread

    def lanes_within(self, seconds: float) -> int:
        """The most lanes whose cautious prediction fits in ``seconds``."""
        room = (seconds - 2.0 * self.spread) / 1.05 - self.fixed
        lanes = room / max(self.per_lane, 1e-12)
        return 1 << 62 if math.isinf(lanes) else max(0, int(lanes))

    def update(self, lanes: int, seconds: float) -> None:
        residual = seconds - self.predict(lanes)
        self.spread = abs(residual) if self.samples == 0 else \
            self.forget * self.spread + (1 - self.forget) * abs(residual)
        f = self.forget
        s0, s1, s2, st, snt = (f * v for v in self._s)
        s0, s1, s2, st, snt = s0 + 1, s1 + lanes, s2 + lanes * lanes, st + seconds, snt + lanes * seconds
        self._s = (s0, s1, s2, st, snt)
        self.samples += 1
        det = s0 * s2 - s1 * s1
        if self.samples >= 3 and det > 1e-9 * s2 * s0:
            per_lane = (s0 * snt - s1 * st) / det
            fixed = (st - per_lane * s1) / s0
            if per_lane > 0 and fixed >= 0:
                self.per_lane, self.fixed = per_lane, fixed
                return
        # Not enough spread in wave sizes to fit both: keep the fixed cost.
        if lanes > 0:
            self.per_lane = max(1e-10, (seconds - self.fixed) / lanes)

    def as_dict(self) -> dict:
        return {"fixed_s": self.fixed, "per_lane_s": self.per_lane,
                "spread_s": self.spread, "samples": self.samples}


def default_wave_cost() -> LinearCost:
    # Priors for a 2-core machine; replaced by measurements from the first wave.
    return LinearCost(fixed=3e-3, per_lane=2e-7)


def default_develop_cost() -> LinearCost:
    return LinearCost(fixed=3e-3, per_lane=4e-8)
