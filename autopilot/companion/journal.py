"""The flight's journal: what the companion says and does, to the flight recorder, in vehicle time.

One object per flight, the only writer of the companion's topics (`logs.topics`): `event(...)`
(/mission), `command(...)` (/command), `cycle(...)` (/state and /planner/cycle); the text the
companion logs (Python's `logging`, logger "autopilot") goes to /log through `handler()`, beside
whatever console handler the command line installs. Without a recorder (the model check, tests)
every call is a no-op.
"""

from __future__ import annotations

import logging
from dataclasses import fields
from typing import TYPE_CHECKING

import numpy as np

from autopilot.outcomes import PlanStatus
from logs import topics

if TYPE_CHECKING:
    from autopilot.companion.controllers import CycleReport
    from autopilot.companion.estimate import QuadState
    from autopilot.vehicle import Vehicle
    from logs.recorder import Recorder

# /planner/cycle: the plan's trajectories (101 x 8 states, 100 x 2 actions, 100 x 8 std: 90 % of a
# log) every PLAN_LOG_EVERY cycles and on every fallback; the action flown and the scalars every cycle
PLAN_LOG_EVERY = 5
TRAJECTORY_FIELDS = ("states", "actions", "std")


def planner_cycle_record(t_s: float, cycle: int, compute_ms: float, report: CycleReport) -> dict:
    """The /planner/cycle message of one cycle: the controller's report, the trajectories only every
    PLAN_LOG_EVERY cycles (and on a fallback), rounded to 0.1 mm / 0.1 mrad (std: 3 digits)."""
    values = {f.name: getattr(report, f.name) for f in fields(report)}
    body = {k: v for k, v in values.items() if k not in TRAJECTORY_FIELDS}
    if report.actions is not None:
        body["action"] = np.round(np.asarray(report.actions)[0], 5)  # what this cycle flew
    if cycle % PLAN_LOG_EVERY == 0 or report.status == PlanStatus.FALLBACK:
        for k in TRAJECTORY_FIELDS:
            if values[k] is not None:
                body[k] = np.round(values[k], 4) if k != "std" else _significant(values[k], 3)
    return {"t_vehicle_s": t_s, "cycle": cycle, "compute_ms": compute_ms, **body}


def _significant(values, digits: int):
    """An array rounded to `digits` significant digits (for small numbers such as the GP's std)."""
    a = np.asarray(values, dtype=float)
    scale = 10.0 ** (digits - 1 - np.floor(np.log10(np.where(a == 0, 1.0, np.abs(a)))))
    return np.round(a * scale) / scale


class FlightJournal:
    def __init__(self, recorder: Recorder | None, vehicle: Vehicle | None = None) -> None:
        self.recorder, self.vehicle = recorder, vehicle

    @property
    def t_s(self) -> float:
        """Vehicle time now (0 before a vehicle is heard)."""
        return 0.0 if self.vehicle is None else self.vehicle.time_s

    def event(self, event: str, **fields) -> None:
        """A /mission event: what happened to the mission (waypoints, safety, episodes, fences)."""
        if self.recorder is not None:
            self.recorder.record(topics.MISSION, {"t_vehicle_s": self.t_s, "event": event, **fields})

    def command(self, kind: str, cycle: int | None, **fields) -> None:
        """A /command record: what the companion commanded (attitude_target, hold_position)."""
        if self.recorder is not None:
            record = {"t_vehicle_s": self.t_s, "cycle": cycle, "kind": kind, "fields": fields}
            self.recorder.record(topics.COMMAND, record, self.t_s or None)

    def cycle(self, state: QuadState, cycle: int, compute_ms: float, report: CycleReport | None, **status) -> None:
        """/state every cycle (with the vehicle's `status`: mode, armed, in_air, heading_rad); the
        /planner/cycle when the controller planned."""
        rec = self.recorder
        if rec is None:
            return
        body = {
            "t_vehicle_s": state.t_s,
            "cycle": cycle,
            "names": list(state.names),
            "values": state.values,
            "altitude_m": state.altitude_m,
            "climb_mps": state.climb_mps,
            "yaw_rad": state.yaw_rad,
            "age_s": state.age_s,
            **status,
        }
        rec.record(topics.STATE, body, state.t_s)
        if report is not None:
            rec.record(topics.PLANNER_CYCLE, planner_cycle_record(state.t_s, cycle, compute_ms, report), state.t_s)

    def handler(self) -> logging.Handler:
        """A logging handler that writes every record to /log (level in lower case, vehicle time)."""
        return _JournalHandler(self)


class _JournalHandler(logging.Handler):
    def __init__(self, journal: FlightJournal) -> None:
        super().__init__(logging.INFO)
        self.journal = journal

    def emit(self, record: logging.LogRecord) -> None:
        rec = self.journal.recorder
        if rec is None:
            return
        try:
            text = record.getMessage()
        except Exception:  # noqa: BLE001  (a bad format string must not stop the flight)
            text = str(record.msg)
        rec.record(topics.LOG, {"t_vehicle_s": self.journal.t_s, "level": record.levelname.lower(), "text": text})
