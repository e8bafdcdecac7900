"""Foxglove well-known schemas derived from the flight topics, so Foxglove shows the flight in 3D
without configuration. The recorder writes them on its own thread beside the source messages.

Frame `world`: ENU (x east, y north, z up, metres from home), as Foxglove's 3D panel expects;
`base_link`: the vehicle's body, FLU (x forward, y left, z up).

| topic | schema | from |
|---|---|---|
| /foxglove/pose | foxglove.PoseInFrame | /state |
| /foxglove/tf | foxglove.FrameTransform (world -> base_link) | /state |
| /foxglove/log | foxglove.Log | /log |
| /foxglove/scene | foxglove.SceneUpdate: planned path (line strip), waypoints (cubes) | /planner/cycle, /mission |
"""

from __future__ import annotations

import math

from autopilot.geometry import euler_to_quaternion, from_heading_frame
from autopilot.vocabulary import X, Y

_VEC3 = {"type": "object", "properties": {k: {"type": "number"} for k in "xyz"}}
_QUAT = {"type": "object", "properties": {k: {"type": "number"} for k in "xyzw"}}
_TIME = {"type": "object", "properties": {"sec": {"type": "integer"}, "nsec": {"type": "integer"}}}
_POSE = {"type": "object", "properties": {"position": _VEC3, "orientation": _QUAT}}

SCHEMAS = {
    "/foxglove/pose": (
        "foxglove.PoseInFrame",
        {"type": "object", "properties": {"timestamp": _TIME, "frame_id": {"type": "string"}, "pose": _POSE}},
    ),
    "/foxglove/tf": (
        "foxglove.FrameTransform",
        {
            "type": "object",
            "properties": {
                "timestamp": _TIME,
                "parent_frame_id": {"type": "string"},
                "child_frame_id": {"type": "string"},
                "translation": _VEC3,
                "rotation": _QUAT,
            },
        },
    ),
    "/foxglove/log": (
        "foxglove.Log",
        {
            "type": "object",
            "properties": {
                "timestamp": _TIME,
                "level": {"type": "integer", "description": "1 debug, 2 info, 3 warning, 4 error, 5 fatal"},
                "message": {"type": "string"},
                "name": {"type": "string"},
                "file": {"type": "string"},
                "line": {"type": "integer"},
            },
        },
    ),
    "/foxglove/scene": (
        "foxglove.SceneUpdate",
        {"type": "object", "properties": {"deletions": {"type": "array"}, "entities": {"type": "array"}}},
    ),
}
LEVELS = {"debug": 1, "info": 2, "warning": 3, "error": 4, "fatal": 5}


def _stamp(t_s: float) -> dict:
    sec = math.floor(t_s)
    return {"sec": int(sec), "nsec": int((t_s - sec) * 1e9)}


def _enu(x_m: float, y_m: float, heading_rad: float, up_m: float) -> dict:
    """Heading frame (x forward, y right) to ENU."""
    north, east = from_heading_frame(x_m, y_m, heading_rad)
    return {"x": east, "y": north, "z": up_m}


def quaternion_enu(roll: float, pitch: float, yaw_ned: float) -> dict:
    """Body FLU in ENU from NED Euler angles (roll, pitch, yaw from north clockwise)."""
    w, x, y, z = euler_to_quaternion(roll, -pitch, math.pi / 2 - yaw_ned)
    return {"w": float(w), "x": float(x), "y": float(y), "z": float(z)}


class FoxgloveDerivation:
    """Turns flight-topic messages into Foxglove messages; keeps the heading and waypoints seen."""

    def __init__(self, scene_period_s: float = 0.2) -> None:
        self.heading_rad = 0.0
        self.altitude_m = 0.0
        self.waypoints: list = []
        self.scene_period_s = scene_period_s  # the planned path is drawn at 5 Hz (vehicle time), not 25
        self._next_scene_s = -float("inf")

    def derive(self, topic: str, d: dict) -> list[tuple[str, dict]]:
        t = d.get("t_vehicle_s")
        if t is None:
            return []
        if topic == "/state":
            v = dict(zip(d.get("names", []), d.get("values", [])))
            if not {"x_m", "y_m", "roll_rad", "pitch_rad"} <= set(v):
                return []
            self.heading_rad = float(d.get("heading_rad", self.heading_rad))
            self.altitude_m = float(d.get("altitude_m", self.altitude_m))
            position = _enu(v["x_m"], v["y_m"], self.heading_rad, self.altitude_m)
            q = quaternion_enu(v["roll_rad"], v["pitch_rad"], float(d.get("yaw_rad", self.heading_rad)))
            stamp = _stamp(t)
            return [
                (
                    "/foxglove/pose",
                    {"timestamp": stamp, "frame_id": "world", "pose": {"position": position, "orientation": q}},
                ),
                (
                    "/foxglove/tf",
                    {
                        "timestamp": stamp,
                        "parent_frame_id": "world",
                        "child_frame_id": "base_link",
                        "translation": position,
                        "rotation": q,
                    },
                ),
            ]
        if topic == "/log":
            return [
                (
                    "/foxglove/log",
                    {
                        "timestamp": _stamp(t),
                        "level": LEVELS.get(d.get("level"), 2),
                        "message": str(d.get("text", "")),
                        "name": "companion",
                        "file": "",
                        "line": 0,
                    },
                )
            ]
        if topic == "/mission" and d.get("event") == "mission":
            self.waypoints = d.get("waypoints", [])
        # a plan cycle updates the scene only when it carries the plan (every 5th cycle is logged in full)
        plan = topic == "/planner/cycle" and d.get("states") is not None
        if topic == "/mission" or (plan and t + 1e-3 >= self._next_scene_s):  # 1 ms: clock rounding
            self._next_scene_s = t + self.scene_period_s
            return [("/foxglove/scene", self._scene(t, d.get("states") if topic == "/planner/cycle" else None))]
        return []

    def _scene(self, t: float, states) -> dict:
        stamp, entities = _stamp(t), []
        ident = {"position": {"x": 0, "y": 0, "z": 0}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}
        if states is not None and len(states):
            pts = [_enu(s[X], s[Y], self.heading_rad, self.altitude_m) for s in states]
            entities.append(
                {
                    "timestamp": stamp,
                    "frame_id": "world",
                    "id": "plan",
                    "lifetime": {"sec": 0, "nsec": 0},
                    "frame_locked": False,
                    "metadata": [],
                    "lines": [
                        {
                            "type": 0,
                            "pose": ident,
                            "thickness": 0.03,
                            "scale_invariant": False,
                            "points": pts,
                            "color": {"r": 0.1, "g": 0.5, "b": 1.0, "a": 1.0},
                            "colors": [],
                            "indices": [],
                        }
                    ],
                }
            )
        cubes = []
        for w in self.waypoints:
            up = self.altitude_m if len(w) < 3 or w[2] is None else -w[2]
            pose = {"position": {"x": w[1], "y": w[0], "z": up}, "orientation": {"x": 0, "y": 0, "z": 0, "w": 1}}
            cubes.append(
                {"pose": pose, "size": {"x": 0.2, "y": 0.2, "z": 0.2}, "color": {"r": 1, "g": 0.2, "b": 0.2, "a": 1}}
            )
        if cubes:
            entities.append(
                {
                    "timestamp": stamp,
                    "frame_id": "world",
                    "id": "waypoints",
                    "lifetime": {"sec": 0, "nsec": 0},
                    "frame_locked": False,
                    "metadata": [],
                    "cubes": cubes,
                }
            )
        return {"deletions": [], "entities": entities}
