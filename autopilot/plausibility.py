"""What physics allows between two samples of one vehicle, and a track that holds to it: one home for
the companion's gate on its state (`companion.estimate`) and the log's judge of ground truth
(`logs.metrics`).

`kinematic_jump` says why a position and velocity cannot follow the last ones; a `Track` keeps the
last accepted sample of a stream, refuses what cannot follow it, and takes a jump as the vehicle's
own reset (an EKF reset, a simulator's new start) only when the old track has fallen silent: at
least `reset_samples` samples in a row, over at least `reset_span_s` of their own time, each able to
follow the one before, and none on the old track between them. Frames injected between the
vehicle's own, however well they agree with each other, never last that long. Samples carry their
vehicle time as `t_s`.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np


def kinematic_jump(p0, v0, p1, v1, dt_s: float, accel_mps2: float, position_noise_m: float, velocity_noise_mps: float):
    """Why position p1 and velocity v1 (m, m/s, any frame, any dimension) cannot follow p0, v0 after
    dt_s under at most `accel_mps2` on each axis, beyond the noise; None when they can.
    |p1 - p0 - v0 dt| <= a dt^2 / 2 + noise and |v1 - v0| <= a dt + noise, per axis."""
    p0, v0, p1, v1 = (np.asarray(a, dtype=float) for a in (p0, v0, p1, v1))
    moved = float(np.max(np.abs(p1 - p0 - v0 * dt_s)))
    if moved > 0.5 * accel_mps2 * dt_s**2 + position_noise_m:
        return f"a position {moved:.2f} m from where the vehicle could be {dt_s:.2f} s later"
    dv = float(np.max(np.abs(v1 - v0)))
    if dv > accel_mps2 * dt_s + velocity_noise_mps:
        return f"a velocity change of {dv:.2f} m/s in {dt_s:.2f} s"
    return None


class Track:
    """The accepted samples of one stream. `why_not(old, new)` says why `new` cannot follow `old`
    (None: it can); it is called only with new.t_s > old.t_s."""

    def __init__(self, why_not: Callable, reset_samples: int = 5, reset_span_s: float = 0.2) -> None:
        self.why_not, self.reset_samples, self.reset_span_s = why_not, reset_samples, reset_span_s
        self.last = None  # the last accepted sample
        self._candidate, self._agreeing = None, 0  # a jump later samples may confirm as a reset
        self._since_s = 0.0  # the vehicle time the candidate's run began

    def offer(self, sample) -> tuple[bool, str | None, bool]:
        """(accepted, why refused, accepted as a reset)."""
        if self.last is None:
            self.last = sample
            return True, None, False
        if sample.t_s <= self.last.t_s:
            return False, "not newer than the last", False
        why = self.why_not(self.last, sample)
        if why is None:
            self.last, self._candidate, self._agreeing = sample, None, 0
            return True, None, False
        agrees = self._candidate is not None and sample.t_s > self._candidate.t_s
        if agrees and self.why_not(self._candidate, sample) is None:
            self._agreeing += 1
        else:
            self._agreeing, self._since_s = 1, sample.t_s
        self._candidate = sample
        if self._agreeing >= self.reset_samples and sample.t_s - self._since_s >= self.reset_span_s - 1e-6:
            self.last, self._candidate, self._agreeing = sample, None, 0
            return True, None, True
        return False, why, False
