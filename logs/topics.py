"""The flight-log topics: the contract between the recorder, the tools and the service.

Every message is JSON. `t_vehicle_s` is vehicle time (the autopilot's clock: time_boot_ms or the
SITL's simulated time); the MCAP log time is wall time (ns since the epoch) and the publish time
is vehicle time (ns). Frames: local NED (x north, y east, z down) for positions and velocities
unless a field says otherwise; angles in radians; body frame FRD.

The table of topics, fields and units is in logs/README.md; the JSON schemas are below.
"""

from __future__ import annotations

# the topic names: use these, never the strings
MAVLINK_IN = "/mavlink/in"  # every MAVLink message from the link (MAVLINK_SCHEMA)
MAVLINK_OUT = "/mavlink/out"  # every MAVLink message the companion sent
STATE = "/state"  # the state estimate of each control cycle
COMMAND = "/command"  # what the companion commanded (attitude targets, holds)
PLANNER_CYCLE = "/planner/cycle"  # the planner's cycle (status, timings, the plan every few cycles)
MISSION = "/mission"  # mission events (waypoints, safety trips, episodes, fences)
LOG = "/log"  # the companion's text log
RECORDER = "/recorder"  # the recorder's own counters, at the end

MAVLINK_SCHEMA = {
    "type": "object",
    "properties": {
        "type": {"type": "string"},
        "src_system": {"type": "integer"},
        "src_component": {"type": "integer"},
        "fields": {"type": "object"},
        "raw_b64": {"type": "string"},
    },
}
TIMED = {"t_vehicle_s": {"type": "number", "description": "vehicle time, s"}}

TOPICS: dict[str, dict] = {
    MAVLINK_IN: MAVLINK_SCHEMA,
    MAVLINK_OUT: MAVLINK_SCHEMA,
    STATE: {
        "type": "object",
        "properties": {**TIMED, "names": {"type": "array"}, "values": {"type": "array"}},
    },
    COMMAND: {"type": "object", "properties": {**TIMED, "kind": {"type": "string"}, "fields": {"type": "object"}}},
    PLANNER_CYCLE: {
        "type": "object",
        "properties": {
            **TIMED,
            "status": {"type": "string"},
            "relaxed_stages": {"type": "integer"},
            "sqp_iterations": {"type": "integer"},
            "qp_iterations": {"type": "integer"},
            "qp_solves": {"type": "integer"},
            "plan_ms": {"type": "number"},  # the planner's share of the cycle (logs before 2026-12-16: cycle_ms)
            "qp_ms": {"type": "number"},
            "linearize_ms": {"type": "number"},
            "deadline_hit": {"type": "boolean"},
            "states": {"type": "array"},
            "actions": {"type": "array"},
            "std": {"type": "array"},  # the model's latent std of each next state along the plan
            "disturbance_mps2": {"type": ["array", "null"]},  # the offset-free estimate on vx, vy
            "speed_margin_mps": {"type": "number"},  # the largest uncertainty tightening of the box
            "fence_margin_m": {"type": "number"},  # ... and of the fence rows
        },
    },
    MISSION: {
        "type": "object",
        "properties": {
            **TIMED,
            "event": {"type": "string"},
            "waypoint_index": {"type": "integer"},
            "north_m": {"type": "number"},
            "east_m": {"type": "number"},
        },
    },
    LOG: {"type": "object", "properties": {**TIMED, "level": {"type": "string"}, "text": {"type": "string"}}},
    RECORDER: {
        "type": "object",
        "properties": {**TIMED, "dropped": {"type": "integer"}, "written": {"type": "integer"}},
    },
}


def plan_ms(cycle: dict) -> float:
    """The planner's time of a /planner/cycle record, wall ms (older logs called it cycle_ms)."""
    return cycle.get("plan_ms", cycle.get("cycle_ms", float("nan")))
