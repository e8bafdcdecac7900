"""A manual flight on our SITL: the scripted pilot flies sticks (RC_CHANNELS_OVERRIDE in ALT_HOLD,
the companion not connected) and our SITL writes its DataFlash log as ArduCopter does (`--dataflash`);
the samples from the .BIN are what the pilot sent and what the vehicle told it, and a model trained
from it learns the sign of the control effectiveness."""

import asyncio

import numpy as np
import pytest

from autopilot.companion.training import load_training_table, settings_for, train_and_check
from autopilot.experiments.stick_pilot import fly_sticks
from autopilot.learning.presets import quadrotor_layout
from logs.dataflash import summarize_bin
from sim.process import sitl_process

pytestmark = [pytest.mark.slow, pytest.mark.sitl]


@pytest.fixture(scope="module")
def sitl_stick_log(tmp_path_factory):
    out = tmp_path_factory.mktemp("sticks") / "sitl_sticks.BIN"
    # free-running (sticks do not release lockstep frames) at 3x: at 10x, and once at 5x in a full suite, a
    # loaded machine's few ms of wall-clock delay on the link put the stick in force a 40 ms sample late in the log
    with sitl_process(["--dataflash", str(out)], speedup=3.0, lockstep=False) as sitl:
        flight = asyncio.run(fly_sticks(sitl.url, 60.0, seed=3))
    assert flight.landed and flight.duration_s >= 59.0
    return flight, out


def test_the_sticks_in_our_sitls_log_are_the_pilots_and_the_states_what_it_was_told(sitl_stick_log):
    flight, path = sitl_stick_log
    summary = summarize_bin(path)
    assert summary["trainable"] and [e["mode"] for e in summary["episodes"]] == ["ALT_HOLD"]
    table = load_training_table(path)
    sent = np.array(flight.sticks)
    t = table["t_vehicle_s"]
    inside = (t > sent[0, 0]) & (t < sent[-1, 0] - 0.04)
    for name, column in (("roll_target_rad", 1), ("pitch_target_rad", 2)):
        # the stick in force over [t, t + dt]: the one sent at t (our controller has no shaping)
        want = np.interp(t[inside], sent[:, 0], sent[:, column])
        assert np.sqrt(np.mean((table[name][inside] - want) ** 2)) < 0.1 * np.sqrt(np.mean(want**2))
    for name, column in (("roll_rad", 3), ("pitch_rad", 4)):
        assert np.sqrt(np.mean((table[name][inside] - np.interp(t[inside], sent[:, 0], sent[:, column])) ** 2)) < 0.01
    told = np.hypot(np.interp(t, sent[:, 0], sent[:, 5]), np.interp(t, sent[:, 0], sent[:, 6]))
    assert np.sqrt(np.mean((np.hypot(table["vx_mps"], table["vy_mps"]) - told)[inside] ** 2)) < 0.03


def test_a_model_from_a_manual_flight_learns_which_way_the_sticks_lean_it(sitl_stick_log):
    _, path = sitl_stick_log
    table = load_training_table(path)
    model, _ = train_and_check(table, quadrotor_layout(), settings_for("quadrotor", num_restarts=1))
    for name, e in model.check["effectiveness"].items():
        assert e["sign_ok_fraction"] >= 0.99, name


def test_a_companion_flights_dataflash_log_agrees_with_its_mcap(tmp_path):
    """A collection flown by the companion on our SITL, logged twice: the companion's MCAP and the
    vehicle's own .BIN (`--dataflash`). At the same vehicle times the .BIN's states are the MCAP's;
    its attitude targets (our controller has no shaping: its target is the companion's) are the
    MCAP's once they have reached the vehicle."""
    from autopilot.companion.flight import collect
    from autopilot.companion.settings import FlightSettings
    from logs.dataflash import samples_at
    from logs.training_source import samples_from_mcap

    path = tmp_path / "vehicle.BIN"
    with sitl_process(["--dataflash", str(path)], speedup=20.0, lockstep=True) as sitl:
        summary, log = collect(sitl.url, FlightSettings(), 20.0, tmp_path / "collect.mcap", seed=2)
    assert summary.result == "complete"
    mcap = samples_from_mcap(log)
    vehicle = samples_at(path, mcap["t_vehicle_s"])
    assert len(vehicle["t_vehicle_s"]) == len(mcap["t_vehicle_s"]) > 400
    for name in ("roll_rad", "pitch_rad", "roll_rate_radps", "vx_mps", "vy_mps"):
        assert np.sqrt(np.mean((vehicle[name] - mcap[name]) ** 2)) < 0.02, name
    # a target takes effect on the vehicle when it arrives, after the state it answers: 0.005-0.025 s,
    # by the phase the lockstep's frames take, and it can change within a flight (under load the RMS at
    # any one lag rose to 0.11 of the target's size); each target is in the log within a control period.
    # Not the first 2 s: the SITL runs free at speedup 20 until the targets engage its lockstep, and
    # under load the first second's targets reached it up to 0.1 s late; nor the last (the landing's)
    for name in ("roll_target_rad", "pitch_target_rad"):
        size = np.sqrt(np.mean(mcap[name] ** 2))
        shifted = [samples_at(path, mcap["t_vehicle_s"] + lag_s)[name] for lag_s in np.arange(0.0, 0.0401, 0.0025)]
        n = min(len(v) for v in shifted) - 1
        nearest = np.min(np.abs(np.stack([v[:n] for v in shifted]) - mcap[name][:n]), axis=0)  # best lag, each
        nearest = nearest[mcap["t_vehicle_s"][:n] >= mcap["t_vehicle_s"][0] + 2.0]
        rms = float(np.sqrt(np.mean(nearest**2)))
        print(name, round(float(size), 4), "RMS at each target's best lag", round(rms, 4))  # shown on failure
        assert rms < 0.1 * size, name
