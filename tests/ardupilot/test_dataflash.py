"""Learning from the autopilot's own DataFlash logs: the firmware writes a .BIN of a flight our
scripted pilot flies by the sticks (ALT_HOLD, then ArduCopter's SYSID mode on the roll axis, the
companion not connected); the samples from it are checked against what the pilot sent and what the
vehicle told it, and the command line inspects it and trains a model from it."""

import asyncio
import os
import shutil
import subprocess
import sys

import numpy as np
import pytest

from autopilot.experiments.stick_pilot import SID_SETTINGS, fly_sticks
from logs.dataflash import samples_from_bin, summarize_bin
from logs.rerun_export import export_rerun
from sim.ardupilot import BOOT_SPEEDUP, arducopter_process, reserve_instance

pytestmark = pytest.mark.ardupilot

FAST_LOG_BITMASK = 176126 | 1  # ArduCopter's default plus ATTITUDE_FAST
SHORT_SID = {**SID_SETTINGS, "SID_T_FADE_IN": 2.0, "SID_T_REC": 20.0, "SID_T_FADE_OUT": 1.0}  # 10 s: refused


@pytest.fixture(scope="module")
def stick_log(arducopter_binary, tmp_path_factory):
    """40 s of sticks in ALT_HOLD and a short SYSID on the roll axis, at speedup 4 (the boot at 10); (pilot, .BIN)."""
    out = tmp_path_factory.mktemp("sticks") / "sticks.BIN"
    params = {"LOG_BITMASK": FAST_LOG_BITMASK}
    with (
        reserve_instance() as instance,
        arducopter_process(
            instance=instance, speedup=4.0, boot_speedup=BOOT_SPEEDUP, params=params, log_path=out.with_suffix(".log")
        ) as ac,
    ):
        flight = asyncio.run(fly_sticks(ac.url, 40.0, seed=5, sysid_axes=("roll",), sid=SHORT_SID))
        logs = sorted((ac.workdir / "logs").glob("*.BIN"))
        assert logs, "ArduCopter wrote no DataFlash log"
        shutil.copy(logs[-1], out)
    assert flight.landed
    return flight, out


def _best_match(t_table, got, t_sent, sent):
    """(rms error, correlation) at the best alignment within two periods: the pilot's command is
    stamped with the telemetry it answered, the log with the autopilot's loop."""
    best = None
    for lag_s in np.arange(-0.08, 0.081, 0.02):
        want = np.interp(t_table + lag_s, t_sent, sent)
        rms = float(np.sqrt(np.mean((want - got) ** 2)))
        if best is None or rms < best[0]:
            best = (rms, float(np.corrcoef(want, got)[0, 1]), float(np.sqrt(np.mean(want**2))))
    return best


def test_the_actions_from_the_log_are_the_pilots_sticks_before_the_shaping(stick_log):
    flight, path = stick_log
    table = samples_from_bin(path)
    sent = np.array(flight.sticks)
    in_alt_hold = table["t_vehicle_s"] < sent[0, 0] + 38.0  # the stick part (SYSID adds its chirp)
    t = table["t_vehicle_s"][in_alt_hold]
    for column, name in ((1, "roll_target_rad"), (2, "pitch_target_rad")):
        rms, corr, size = _best_match(t, table[name][in_alt_hold], sent[:, 0], sent[:, column])
        assert corr >= 0.99 and rms <= 0.1 * size, (name, rms, corr, size)


def test_the_states_from_the_log_are_what_the_vehicle_sent_the_pilot(stick_log):
    flight, path = stick_log
    table = samples_from_bin(path)
    sent = np.array(flight.sticks)
    t = table["t_vehicle_s"]
    inside = (t > sent[0, 0]) & (t < sent[-1, 0])
    t = t[inside]
    for got, column in ((table["roll_rad"], 3), (table["pitch_rad"], 4)):
        assert np.sqrt(np.mean((got[inside] - np.interp(t, sent[:, 0], sent[:, column])) ** 2)) < 0.01
    speed = np.hypot(table["vx_mps"], table["vy_mps"])[inside]  # the heading frame turns the same way
    told = np.hypot(np.interp(t, sent[:, 0], sent[:, 5]), np.interp(t, sent[:, 0], sent[:, 6]))
    assert np.sqrt(np.mean((speed - told) ** 2)) < 0.03


def test_sysid_mode_flew_its_chirp_on_the_roll_axis_and_the_log_holds_it(stick_log):
    _, path = stick_log
    summary = summarize_bin(path)
    assert summary["trainable"] and {e["mode"] for e in summary["episodes"]} >= {"ALT_HOLD", "SYSTEMID"}
    sysid = next(e for e in summary["episodes"] if e["mode"] == "SYSTEMID")
    assert sysid["end_s"] - sysid["start_s"] >= SHORT_SID["SID_T_REC"]
    table = samples_from_bin(path)
    chirp = (table["t_vehicle_s"] >= sysid["start_s"]) & (table["t_vehicle_s"] <= sysid["end_s"])
    magnitude_rad = np.radians(SHORT_SID["SID_MAGNITUDE"])
    assert np.max(np.abs(table["roll_target_rad"][chirp])) >= 0.8 * magnitude_rad  # the chirp, before shaping
    assert np.std(table["roll_target_rad"][chirp]) > 2 * np.std(table["pitch_target_rad"][chirp])


def test_a_model_too_fast_for_the_log_is_refused_with_the_setting_that_fixes_it(stick_log):
    _, path = stick_log
    with pytest.raises(ValueError, match=r"XKF1 at 25 Hz \(needs 90\).*LOG_BITMASK") as e:
        samples_from_bin(path, dt_s=0.01)
    assert "\n" not in str(e.value)


def test_inspect_train_and_rerun_from_the_command_line(stick_log, tmp_path):
    _, path = stick_log
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1"}
    cli = [sys.executable, "-m", "autopilot.cli"]
    shown = subprocess.run([*cli, "logs", "inspect", str(path)], capture_output=True, text=True, env=env, timeout=120)
    assert shown.returncode == 0, shown.stderr
    assert "ArduPilot DataFlash log" in shown.stdout and "ANG 400 Hz" in shown.stdout
    assert "trainable:" in shown.stdout and "in ALT_HOLD" in shown.stdout and "in SYSTEMID" in shown.stdout
    model = tmp_path / "model.npz"
    trained = subprocess.run(
        [*cli, "train", str(path), "--preset", "quadrotor", "--restarts", "2", "--out", str(model)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert trained.returncode == 0, trained.stderr
    assert model.is_file() and "expected sign at 100.0%" in trained.stdout, trained.stdout
    rrd = tmp_path / "sticks.rrd"
    assert export_rerun(path, rrd) > 1000 and rrd.stat().st_size > 10_000


def test_a_companion_flight_on_the_firmware_logs_its_targets_and_the_shaping_inverse_recovers_them(
    arducopter_binary, instance, tmp_path
):
    """The companion's excitation flight on the firmware (over our physics, in lockstep): the .BIN's
    GUIDED part with attitude targets is used, its actions are the companion's own (GUIA), its states
    the MCAP's; and the shaping's inverse, from ANG alone, recovers those targets (the check of the
    action a hand-flown log gets, here against the real targets)."""
    from autopilot.companion.flight import collect
    from autopilot.companion.settings import FlightSettings
    from logs.dataflash import _interval_means, read_flight, samples_at, shaping_input_rad
    from logs.training_source import samples_from_mcap

    path = tmp_path / "guided.BIN"
    process = dict(physics="jsbsim", lockstep=True, speedup=20.0, params={"LOG_BITMASK": FAST_LOG_BITMASK})
    with arducopter_process(instance=instance, log_path=tmp_path / "arducopter.log", **process) as ac:
        summary, log = collect(ac.url, FlightSettings(lockstep=True), 20.0, tmp_path / "collect.mcap", seed=4)
        shutil.copy(sorted((ac.workdir / "logs").glob("*.BIN"))[-1], path)
    assert summary.result == "complete"
    parts = summarize_bin(path)["episodes"]
    assert [p["mode"] for p in parts] == ["GUIDED"] and parts[0]["end_s"] - parts[0]["start_s"] >= 19.0
    mcap = samples_from_mcap(log)
    vehicle = samples_at(path, mcap["t_vehicle_s"])
    n = len(vehicle["t_vehicle_s"])
    for name in ("roll_rad", "pitch_rad", "vx_mps", "vy_mps"):
        assert np.sqrt(np.mean((vehicle[name] - mcap[name][:n]) ** 2)) < 0.02, name
    flight = read_flight(path)
    ang, guia = flight.series["ANG"], flight.series["GUIA"]
    t = guia["t_s"][5:-5]
    for des, field in (("DesRoll", "Roll"), ("DesPitch", "Pitch")):
        target = np.radians(guia[field][5:-5])
        size = np.sqrt(np.mean(target**2))
        recovered = _interval_means(ang["t_s"], shaping_input_rad(ang["t_s"], np.radians(ang[des]), 0.15), t, 0.04)
        shaped = _interval_means(ang["t_s"], np.radians(ang[des]), t, 0.04)
        assert np.sqrt(np.mean((recovered - target) ** 2)) < 0.15 * size
        assert np.sqrt(np.mean((shaped - target) ** 2)) > 0.4 * size  # the shaped target is not the input
