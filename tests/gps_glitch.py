"""A GPS glitch injected from a second link, the same way on both vehicles: ArduPilot's SITL
parameters SIM_GPS1_GLTCH_X / _Y (degrees of latitude / longitude; our SITL takes the same)."""

from __future__ import annotations

import math
import threading

from pymavlink import mavutil

from autopilot.geometry import EARTH_RADIUS_M

GLITCH_X, GLITCH_Y = b"SIM_GPS1_GLTCH_X", b"SIM_GPS1_GLTCH_Y"


def north_deg(metres: float) -> float:
    return math.degrees(metres / EARTH_RADIUS_M)


class GpsGlitcher(threading.Thread):
    """On `url` (the vehicle's second port): once its LOCAL_POSITION_NED is within `radius_m` of
    `near_ne_m`, the GPS is offset `north_m` for `duration_s` of vehicle time (time_boot_ms), then
    put back. `on_ms` / `off_ms`: the vehicle times it was set and cleared."""

    def __init__(self, url: str, near_ne_m, north_m: float, duration_s: float, radius_m: float = 0.3) -> None:
        super().__init__(daemon=True)
        self.url, self.near, self.north_m, self.duration_s, self.radius_m = (
            url,
            near_ne_m,
            north_m,
            duration_s,
            radius_m,
        )
        self.on_ms: int | None = None
        self.off_ms: int | None = None
        self.stop = threading.Event()
        self.error: Exception | None = None

    def run(self) -> None:
        try:
            self._run()
        except Exception as e:  # noqa: BLE001  (reported by the test)
            self.error = e

    def _connect(self):
        """The vehicle's second port (ArduCopter opens it once its first client has connected)."""
        while not self.stop.is_set():
            try:
                return mavutil.mavlink_connection(self.url, source_system=250, source_component=190)
            except ConnectionRefusedError:
                self.stop.wait(0.2)  # not listening yet: try again
        return None

    def _run(self) -> None:
        m = self._connect()
        if m is None:
            return
        try:
            while not self.stop.is_set() and m.wait_heartbeat(timeout=1) is None:
                pass
            m.mav.command_long_send(1, 1, mavutil.mavlink.MAV_CMD_SET_MESSAGE_INTERVAL, 0, 32, 1e5, 0, 0, 0, 0, 0)
            while not self.stop.is_set() and self.off_ms is None:
                msg = m.recv_match(type="LOCAL_POSITION_NED", blocking=True, timeout=0.5)
                if msg is None:
                    continue
                if self.on_ms is None and math.hypot(msg.x - self.near[0], msg.y - self.near[1]) < self.radius_m:
                    m.mav.param_set_send(1, 1, GLITCH_X, north_deg(self.north_m), 9)
                    self.on_ms = msg.time_boot_ms
                elif self.on_ms is not None and msg.time_boot_ms - self.on_ms >= self.duration_s * 1000:
                    m.mav.param_set_send(1, 1, GLITCH_X, 0.0, 9)
                    self.off_ms = msg.time_boot_ms
        finally:
            m.close()


def fly_through_a_glitch(
    url: str, side_url: str, model, log_path, north_m: float = 3.0, duration_s: float = 10.0, lockstep: bool = False
):
    """The rectangle in its fence (-3, 3, -4, 4) on the vehicle at `url` (`lockstep`: it is a simulator
    in lockstep); at the first waypoint the GPS is offset `north_m` for `duration_s` from `side_url`.
    Returns (summary, log, glitcher)."""
    from autopilot.companion.flight import fly
    from autopilot.companion.missions import Fence, Mission
    from autopilot.companion.settings import FlightSettings
    from autopilot.experiments.pipeline import RECTANGLE
    from autopilot.vocabulary import RECTANGLE_FENCE_M

    glitch = GpsGlitcher(side_url, (RECTANGLE[0].north_m, RECTANGLE[0].east_m), north_m, duration_s)
    glitch.start()
    try:
        mission = Mission(RECTANGLE, Fence.box(*RECTANGLE_FENCE_M))
        summary, log = fly(url, FlightSettings(lockstep=lockstep), model, mission, log_path)
    finally:
        glitch.stop.set()
        glitch.join(5)
    assert glitch.error is None and glitch.on_ms is not None, glitch.error
    return summary, log, glitch


def assert_descended_inside_the_box_and_fence(summary, log, glitch) -> list[dict]:
    """One trip, a descent, within 1 s of the glitch; by SIM_STATE the true speed within the box in
    every phase and never outside the fence; the EKF's report of the glitch and the fence made
    report-only in the log; landed and disarmed. Returns the /mission events."""
    from logs.metrics import flight_metrics
    from logs.reader import read_log

    m = flight_metrics(log)
    print(m)  # shown when an assertion fails
    assert summary.result == "safety" and m["truth_source"] == "SIM_STATE"
    trips = m["safety_trips"]
    assert len(trips) == 1 and trips[0]["action"] == "descend" and "EKF horizontal position" in trips[0]["reason"]
    assert trips[0]["t_vehicle_s"] - glitch.on_ms / 1000 <= 1.0  # seen within a second
    assert m["max_speed_flight_mps"] <= 1.05 and m["fence_breach_m"] == 0.0
    events = [r.data for r in read_log(log, topics=["/mission"])]
    verdicts = [e["verdict"] for e in events if e["event"] == "estimator" and e["source"] == "ekf"]
    assert verdicts[:2] == ["healthy", "innovations high"]  # the EKF's report of the glitch, in the log
    kinds = [e["event"] for e in events]
    assert kinds.index("vehicle_fence_report_only") > kinds.index("safety_trip")
    assert "landed and disarmed" in [r.data["text"] for r in read_log(log, topics=["/log"])]
    return events
