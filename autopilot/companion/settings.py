"""How the companion flies (FlightSettings) and what one flight did (FlightSummary)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from autopilot.outcomes import FlightResult
from autopilot.vocabulary import QUAD_DT_S


@dataclass(frozen=True)
class FlightSettings:
    """How the companion flies; every field can come from the CLI or a TOML file."""

    altitude_m: float = 2.0  # flight altitude above home (a waypoint's D overrides it)
    speed_limit_mps: float = 1.0  # the MPC's speed limit (the paper's 1 m/s); the collection flies up to it
    # the speed limit's shape: "box" |vx|, |vy| in the held heading's frame (the paper's), "disk" |v|
    speed_shape: str = "box"
    # the collection's field: > 0 fast runs across the square +-this many m around home at up to the
    # speed limit; 0 the pull back to home (below 0.9 of the limit); None: 0 up to 1 m/s, else
    # 3.5 s times the limit (room to reach it and brake)
    excitation_field_m: float | None = None
    heading_deg: float | None = None  # held heading, deg from north; None: the vehicle's heading at start
    control_rate_hz: float = 1.0 / QUAD_DT_S  # control cycles per second of vehicle time (the paper's 0.04 s)
    telemetry_rate_hz: float = 50.0  # ATTITUDE and LOCAL_POSITION_NED rates asked for
    mode: str = "GUIDED"  # the guided mode to fly in: GUIDED or GUIDED_NOGPS
    link_timeout_s: float = 1.0  # wall seconds without any message from the vehicle: link lost
    link_lost_abort_s: float = 30.0  # wall seconds of link loss after which the flight is given up
    # wall seconds without new telemetry before the last target is sent again: a lost target stalls a
    # lockstep simulator until then (a real autopilot only hears its setpoint again)
    resend_s: float = 0.05
    arm_timeout_s: float = 120.0  # wall seconds of arming retries before giving up
    position_timeout_s: float = 120.0  # wall seconds to wait for LOCAL_POSITION_NED (the EKF origin)
    takeoff_timeout_s: float = 60.0  # wall seconds to reach the flight altitude
    climb_gain_per_s: float = 1.0  # altitude loop: climb-rate request per metre of altitude error
    max_climb_mps: float = 0.5  # altitude loop: largest climb or descent rate requested
    gcs_sysids: tuple[int, ...] = (255,)  # ground stations allowed to change the mission (MAVProxy, QGC: 255)
    request_truth: bool = True  # ask for SIM_STATE (ground truth; simulators only, a refusal is fine)
    planning_budget_s: float = 0.03  # wall time the planner may take per cycle (of the 0.04 s period)
    # the vehicle is a simulator in lockstep, which waits for the companion (`autopilot sim
    # --lockstep`, the firmware over `sim.json_backend --lockstep`): each cycle plans to its end, with
    # no wall-clock budget, and the flight runs in a LockstepLoop (`autopilot.link.lockstep`: it
    # answers the simulator's frame markers, its clock is vehicle time), so a slow or busy computer
    # changes nothing in the flight. Never on a real vehicle: it does not wait
    lockstep: bool = False
    # latency compensation: the planner starts from the state predicted forward by its age when the
    # target arrives (measured with TIMESYNC), with the model and the targets already sent, by at
    # most this long; 0: off
    max_compensated_age_s: float = 0.2

    def __post_init__(self) -> None:
        if not 0.3 <= self.altitude_m <= 100:
            raise ValueError(f"altitude must be within 0.3..100 m, got {self.altitude_m}")
        if self.mode not in ("GUIDED", "GUIDED_NOGPS"):
            raise ValueError(f"mode must be GUIDED or GUIDED_NOGPS, got {self.mode!r}")
        if not (1 <= self.control_rate_hz <= 100 and self.telemetry_rate_hz >= self.control_rate_hz):
            raise ValueError("control rate must be 1..100 Hz and telemetry at least as fast")
        if self.speed_shape not in ("box", "disk"):
            raise ValueError(f"the speed limit's shape is box or disk, not {self.speed_shape!r}")
        if not (math.isfinite(self.speed_limit_mps) and 0.2 <= self.speed_limit_mps <= 10.0):
            raise ValueError(f"the speed limit must be within 0.2..10 m/s, got {self.speed_limit_mps}")
        field_m = self.excitation_field_m
        if field_m is not None and not (math.isfinite(field_m) and 0 <= field_m <= 100):
            raise ValueError(f"the collection's field must be within 0..100 m (0: the pull to home), got {field_m}")
        if self.heading_deg is not None and not math.isfinite(self.heading_deg):
            raise ValueError("heading must be a finite number of degrees")
        if not (math.isfinite(self.max_compensated_age_s) and 0 <= self.max_compensated_age_s <= 1.0):
            raise ValueError(f"the largest compensated age must be within 0..1 s, got {self.max_compensated_age_s}")
        if not 0 < self.planning_budget_s <= self.period_s:
            raise ValueError(f"the planning budget must be within the control period, got {self.planning_budget_s} s")

    @property
    def period_s(self) -> float:
        return 1.0 / self.control_rate_hz

    @property
    def field_m(self) -> float:
        """The collection's field half-size, m (0: the pull back to home)."""
        if self.excitation_field_m is not None:
            return self.excitation_field_m
        return 0.0 if self.speed_limit_mps <= 1.0 else 3.5 * self.speed_limit_mps


@dataclass
class FlightSummary:
    """What one `fly()` did."""

    result: FlightResult = FlightResult.RUNNING
    cycles: int = 0
    cycle_ms: list[float] = field(default_factory=list)  # compute time per cycle, wall ms
    deadline_misses: int = 0  # cycles whose compute took longer than the period
    late_cycles: int = 0  # cycles skipped because telemetry arrived late (vehicle time)
    link_losses: int = 0
    fallbacks: int = 0  # cycles flown on the level-hover fallback
    relaxations: int = 0  # cycles whose plan relaxed constraints
    safety_trips: int = 0  # times the safety monitor took the vehicle (hold or land)
    hold_cycles: int = 0  # cycles the autopilot held position for the monitor
    stale_cycles: int = 0  # cycles without a state the gate accepted (the safety layer held)
    resends: int = 0  # targets sent again after `resend_s` without new telemetry
    state_resets: int = 0  # jumps the gate took as the vehicle's own resets (EKF resets)
    # what was refused or failed on the way, by kind (the link's bad frames, the gate's refusals, other
    # systems' messages, bugs caught): filled in at the end of the flight
    counters: dict[str, int] = field(default_factory=dict)
    waypoints_reached: list[tuple[int, float]] = field(default_factory=list)  # (index, vehicle time s)

    def merge(self, other: FlightSummary) -> None:
        """Add another flight phase's counts to these (the result is the latest phase's)."""
        self.result = other.result
        self.cycles += other.cycles
        self.cycle_ms += other.cycle_ms
        for name in (
            "deadline_misses",
            "late_cycles",
            "link_losses",
            "fallbacks",
            "relaxations",
            "safety_trips",
            "hold_cycles",
            "stale_cycles",
            "state_resets",
            "resends",
        ):
            setattr(self, name, getattr(self, name) + getattr(other, name))
        self.waypoints_reached += other.waypoints_reached

    def as_dict(self) -> dict:
        c = np.asarray(self.cycle_ms, dtype=float)
        return {
            "result": self.result,
            "cycles": self.cycles,
            "cycle_ms_median": float(np.median(c)) if len(c) else None,
            "cycle_ms_p99": float(np.percentile(c, 99)) if len(c) else None,
            "deadline_misses": self.deadline_misses,
            "late_cycles": self.late_cycles,
            "link_losses": self.link_losses,
            "fallbacks": self.fallbacks,
            "relaxations": self.relaxations,
            "safety_trips": self.safety_trips,
            "hold_cycles": self.hold_cycles,
            "stale_cycles": self.stale_cycles,
            "resends": self.resends,
            "state_resets": self.state_resets,
            "counters": dict(self.counters),
            "waypoints_reached": [i for i, _ in self.waypoints_reached],
        }
