"""The fault model for tests: a faulty link (loss, latency, outages) and noisy sensors.

All in vehicle time and seeded: the vehicle's one random generator draws every lost message and every
noise sample, in the order they happen, so a seed replays a run. SIM_STATE (the truth) is never noisy.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np

from autopilot.link import Link
from sim.quadrotor_fdm import VehicleTruth


@dataclass(frozen=True)
class LinkFaults:
    """Faults of one link, for tests; all seeded, all in vehicle time."""

    loss: float = 0.0  # probability that a message (either way) is lost
    latency_s: float = 0.0  # delay of every outgoing message
    outage_start_s: float | None = None  # the link is dead from this vehicle time ...
    outage_s: float = 0.0  # ... for this long

    def __post_init__(self) -> None:
        if not 0.0 <= self.loss <= 1.0 or self.latency_s < 0 or self.outage_s < 0:
            raise ValueError("loss must be in [0, 1]; latency and outage lengths >= 0")

    def down(self, t_s: float) -> bool:
        return self.outage_start_s is not None and self.outage_start_s <= t_s < self.outage_start_s + self.outage_s


@dataclass(frozen=True)
class SensorNoise:
    """Standard deviations of the noise on the telemetry the vehicle reports (never on SIM_STATE)."""

    position_m: float = 0.0
    velocity_mps: float = 0.0
    attitude_rad: float = 0.0

    def measure(self, truth: VehicleTruth, rng: np.random.Generator) -> VehicleTruth:
        """What the vehicle's sensors report: the truth plus this noise (the truth itself when there is none)."""
        if not (self.position_m or self.velocity_mps or self.attitude_rad):
            return truth
        return VehicleTruth(
            time_s=truth.time_s,
            position_ned_m=truth.position_ned_m + self.position_m * rng.normal(size=3),
            velocity_ned_mps=truth.velocity_ned_mps + self.velocity_mps * rng.normal(size=3),
            euler_rad=truth.euler_rad + self.attitude_rad * rng.normal(size=3),
            body_rates_radps=truth.body_rates_radps,
            specific_force_body_mps2=truth.specific_force_body_mps2,
            height_agl_m=truth.height_agl_m,
            on_ground=truth.on_ground,
        )


@dataclass
class FaultyLink:
    """A link seen through its faults: an outage or loss drops a message either way; latency delays outgoing ones."""

    link: Link
    faults: LinkFaults
    rng: np.random.Generator  # the vehicle's generator, shared by every link and the sensor noise
    clock_s: Callable[[], float]  # the vehicle time now
    delayed: deque[tuple[float, bytes]] = field(default_factory=deque)  # (due vehicle time s, frame) under latency
    lost: int = 0  # messages lost to the fault model, either way

    def receive(self) -> Iterator:
        """The messages waiting on the link that the faults let through (lazily: one drawn per step)."""
        while (msg := self.link.recv_nowait()) is not None:
            if not self._lose():
                yield msg

    def send(self, msg) -> None:
        """Send `msg` (None: nothing) now, later under latency, or never when the faults lose it."""
        if msg is None or self._lose():
            return
        if self.faults.latency_s > 0:
            self.delayed.append((self.clock_s() + self.faults.latency_s, self.link.codec.encode(msg)))
            return
        self.link.send(msg)

    def flush(self) -> None:
        """Send the delayed frames that are due."""
        while self.delayed and self.delayed[0][0] <= self.clock_s():
            self.link.send_bytes(self.delayed.popleft()[1])

    def _lose(self) -> bool:
        f = self.faults
        if f.down(self.clock_s()) or (f.loss and self.rng.random() < f.loss):
            self.lost += 1
            return True
        return False
