import os

os.environ.setdefault("MAVLINK20", "1")
from pymavlink import mavutil  # noqa: E402

from autopilot.cli import main  # noqa: E402
from autopilot.link import mavlink  # noqa: E402
from logs.mavlink_log import mavlink_record  # noqa: E402
from logs.reader import read_log  # noqa: E402
from logs.recorder import Recorder  # noqa: E402


def test_mavlink_traffic_round_trips_to_a_tlog_that_pymavlink_reads(tmp_path):
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    sent = []
    with Recorder(tmp_path / "f.mcap") as rec:
        for k in range(10):
            msg = mav.attitude_encode(k * 40, 0.1, -0.2, float("nan") if k == 3 else 0.3, 0, 0, 0)
            msg.pack(mav)  # frames it (and gives it its raw buffer)
            sent.append(msg)
            rec.record("/mavlink/in", mavlink_record(msg))
        hb = mav.heartbeat_encode(2, 3, 81, 0, 3)
        hb.pack(mav)
        rec.record("/mavlink/out", mavlink_record(hb))
    records = [m for m in read_log(tmp_path / "f.mcap") if m.topic.startswith("/mavlink")]
    assert records[3].data["fields"]["yaw"] == "nan" and records[0].data["type"] == "ATTITUDE"
    assert main(["logs", "tlog", str(tmp_path / "f.mcap"), "-o", str(tmp_path / "f.tlog")]) == 0
    log = mavutil.mavlink_connection(str(tmp_path / "f.tlog"))
    got = []
    while (m := log.recv_match()) is not None:
        got.append(m)
    assert [m.get_type() for m in got] == ["ATTITUDE"] * 10 + ["HEARTBEAT"]
    assert [m.time_boot_ms for m in got[:10]] == [k * 40 for k in range(10)]
