"""Foxglove well-known schemas derived from the flight topics, so Foxglove shows the flight in 3D
without configuration. The recorder writes them on its own thread beside the source messages,
built with the foxglove-sdk's own message types and written protobuf-encoded with their schemas
(`docs/foxglove_layout.json` opens a log with the 3D scene, Figure 5's plots and the log).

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

import foxglove.messages as fm

from autopilot.geometry import euler_to_quaternion, from_heading_frame
from autopilot.vocabulary import X, Y
from logs import topics

SCHEMAS = {  # topic -> the foxglove-sdk message type (protobuf; its schema travels in the log)
    "/foxglove/pose": fm.PoseInFrame,
    "/foxglove/tf": fm.FrameTransform,
    "/foxglove/log": fm.Log,
    "/foxglove/scene": fm.SceneUpdate,
}
LEVELS = {"debug": fm.LogLevel.Debug, "info": fm.LogLevel.Info, "warning": fm.LogLevel.Warning}
LEVELS.update(error=fm.LogLevel.Error, fatal=fm.LogLevel.Fatal)
_IDENTITY = fm.Quaternion(x=0.0, y=0.0, z=0.0, w=1.0)
_PLAN_COLOUR = fm.Color(r=0.1, g=0.5, b=1.0, a=1.0)
_WAYPOINT_COLOUR = fm.Color(r=1.0, g=0.2, b=0.2, a=1.0)
_WAYPOINT_SIZE = fm.Vector3(x=0.2, y=0.2, z=0.2)


def _stamp(t_s: float) -> fm.Timestamp:
    sec = math.floor(t_s)
    return fm.Timestamp(sec=int(sec), nsec=int((t_s - sec) * 1e9))


def _enu(x_m: float, y_m: float, heading_rad: float, up_m: float) -> tuple[float, float, float]:
    """Heading frame (x forward, y right) to ENU."""
    north, east = from_heading_frame(float(x_m), float(y_m), heading_rad)
    return east, north, up_m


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

    def derive(self, topic: str, d: dict) -> list[tuple[str, fm.FoxgloveMessage]]:
        t = d.get("t_vehicle_s")
        if t is None:
            return []
        if topic == topics.STATE:
            v = dict(zip(d.get("names", []), d.get("values", [])))
            if not {"x_m", "y_m", "roll_rad", "pitch_rad"} <= set(v):
                return []
            self.heading_rad = float(d.get("heading_rad", self.heading_rad))
            self.altitude_m = float(d.get("altitude_m", self.altitude_m))
            x, y, z = _enu(v["x_m"], v["y_m"], self.heading_rad, self.altitude_m)
            q = quaternion_enu(v["roll_rad"], v["pitch_rad"], float(d.get("yaw_rad", self.heading_rad)))
            orientation = fm.Quaternion(**q)
            stamp = _stamp(t)
            pose = fm.Pose(position=fm.Vector3(x=x, y=y, z=z), orientation=orientation)
            tf = fm.FrameTransform(
                timestamp=stamp,
                parent_frame_id="world",
                child_frame_id="base_link",
                translation=fm.Vector3(x=x, y=y, z=z),
                rotation=orientation,
            )
            return [
                ("/foxglove/pose", fm.PoseInFrame(timestamp=stamp, frame_id="world", pose=pose)),
                ("/foxglove/tf", tf),
            ]
        if topic == topics.LOG:
            level = LEVELS.get(d.get("level"), fm.LogLevel.Info)
            text = str(d.get("text", ""))
            return [("/foxglove/log", fm.Log(timestamp=_stamp(t), level=level, message=text, name="companion"))]
        if topic == topics.MISSION and d.get("event") == "mission":
            self.waypoints = d.get("waypoints", [])
        # a plan cycle updates the scene only when it carries the plan (every 5th cycle is logged in full)
        plan = topic == topics.PLANNER_CYCLE and d.get("states") is not None
        if topic == topics.MISSION or (plan and t + 1e-3 >= self._next_scene_s):  # 1 ms: clock rounding
            self._next_scene_s = t + self.scene_period_s
            return [("/foxglove/scene", self._scene(t, d.get("states") if topic == topics.PLANNER_CYCLE else None))]
        return []

    def _scene(self, t: float, states) -> fm.SceneUpdate:
        """The planned path as a line strip and the waypoints as cubes, in `world`."""
        stamp, entities = _stamp(t), []
        origin = fm.Pose(position=fm.Vector3(x=0.0, y=0.0, z=0.0), orientation=_IDENTITY)
        if states is not None and len(states):
            points = [
                fm.Point3(x=e, y=n, z=u)
                for e, n, u in (_enu(s[X], s[Y], self.heading_rad, self.altitude_m) for s in states)
            ]
            line = fm.LinePrimitive(
                type=fm.LinePrimitiveLineType.LineStrip, pose=origin, thickness=0.03, points=points, color=_PLAN_COLOUR
            )
            entities.append(fm.SceneEntity(timestamp=stamp, frame_id="world", id="plan", lines=[line]))
        cubes = []
        for w in self.waypoints:
            up = self.altitude_m if len(w) < 3 or w[2] is None else -w[2]
            at = fm.Pose(position=fm.Vector3(x=float(w[1]), y=float(w[0]), z=float(up)), orientation=_IDENTITY)
            cubes.append(fm.CubePrimitive(pose=at, size=_WAYPOINT_SIZE, color=_WAYPOINT_COLOUR))
        if cubes:
            entities.append(fm.SceneEntity(timestamp=stamp, frame_id="world", id="waypoints", cubes=cubes))
        return fm.SceneUpdate(entities=entities)
