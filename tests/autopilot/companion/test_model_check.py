"""The model check on real ArduCopter data (tests/data/arducopter_excitation.npz: 200 s of the
companion's excitation flight on ArduCopter 4.7 SITL, seed 0), and `fly` refusing what fails it."""

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from autopilot.cli import main
from autopilot.companion.model_check import closed_loop, refusal, speed_refusal
from autopilot.companion.training import settings_for, train_and_check
from autopilot.learning.dataset import load_table
from autopilot.learning.model_file import load_model, save_model
from autopilot.learning.presets import quadrotor_layout

pytestmark = pytest.mark.slow  # trains and flies models: about 20 s

DATA = Path(__file__).resolve().parents[2] / "data" / "arducopter_excitation.npz"


@pytest.fixture(scope="module")
def table():
    return load_table(DATA)


@pytest.fixture(scope="module")
def good(table):
    model, _ = train_and_check(table, quadrotor_layout(), settings_for("quadrotor", num_restarts=3))
    return model


def test_model_trained_on_arducopter_data_passes_its_check(good):
    check = good.check
    assert check["passed"], check["reasons"]
    assert check["effectiveness_sign_ok_fraction"] >= 0.99
    c = check["closed_loop"]
    assert c["waypoints_reached"] == c["waypoints_total"] == 4
    assert c["max_speed_mps"] <= 1.05 and c["fence_breach_m"] == 0.0
    # 4000 rows, one episode: its first two rows lack the target history
    assert check["training"] == {"objective": "vfe", "prior_mean": "linear", "transitions": 3997, "state_age_s": None}


def test_check_travels_with_the_model_file(good, tmp_path):
    loaded = load_model(save_model(good, tmp_path / "m.npz"))
    assert loaded.check == good.check
    assert refusal(loaded) is None


def test_sign_flipped_pitch_effectiveness_fails_the_check(table):
    flipped = dict(table, pitch_target_rad=-table["pitch_target_rad"])  # as if the pitch target were wired backwards
    model, _ = train_and_check(flipped, quadrotor_layout(), settings_for("quadrotor", num_restarts=2))
    check = model.check
    assert not check["passed"]
    e = check["effectiveness"]["d(pitch_rate_radps)/dt <- pitch_target_rad"]
    assert e["sign_ok_fraction"] < 0.01
    assert any("pitch_target_rad" in r and "expected (positive) sign" in r for r in check["reasons"])
    assert "failed its check" in refusal(model)


def test_closed_loop_catches_a_planner_that_runs_away_on_its_model(good):
    """Negating the roll GP's linear prior mean turns its restoring terms into a runaway; the
    planner flown against that model must not reach the box's waypoints inside the fence."""
    gp = good.gps[0]
    broken_gp = dataclasses.replace(gp, linear_weights=-gp.linear)
    broken = type(good)(good.layout, (broken_gp, *good.gps[1:]), good.data_min, good.data_max)
    report, reasons = closed_loop(broken, max_cycles=300)
    assert reasons, report


def test_fly_refuses_a_failing_model_before_connecting(table, tmp_path, capsys):
    flipped = dict(table, pitch_target_rad=-table["pitch_target_rad"])
    model, _ = train_and_check(flipped, quadrotor_layout(), settings_for("quadrotor", num_restarts=1))
    path = save_model(model, tmp_path / "flipped.npz")
    # port 9 (discard) on loopback: nothing listens there; a connect attempt would fail differently
    rc = main(["fly", "--model", str(path), "--waypoint", "1,1", "--connect", "tcp:127.0.0.1:9", "--rerun", "none"])
    assert rc != 0
    err = capsys.readouterr().err
    assert "failed its check" in err and "--force" in err
    assert len(err.strip().splitlines()) == 1
    assert not list(tmp_path.glob("*.mcap"))


def test_fly_refuses_a_model_without_a_check(good, tmp_path, capsys):
    path = save_model(type(good)(good.layout, good.gps, good.data_min, good.data_max), tmp_path / "old.npz")
    rc = main(["fly", "--model", str(path), "--waypoint", "1,1", "--connect", "tcp:127.0.0.1:9"])
    assert rc != 0
    assert "no model check" in capsys.readouterr().err


def test_effectiveness_is_measured_on_the_data_not_assumed(good, table):
    """The report's median slope is the GP's: about +100 (rad/s^2)/rad on ArduCopter for both axes."""
    for e in good.check["effectiveness"].values():
        assert 50.0 < e["median"] < 200.0
    assert np.isfinite(list(good.check["heldout"]["vx_mps"].values())).all()


def test_fly_refuses_a_speed_limit_far_beyond_the_training_data(good, tmp_path, capsys):
    """The committed data reached about 0.8 m/s: 1 m/s is flown, 3 m/s is refused with what to do."""
    assert speed_refusal(good, 1.0) is None
    path = save_model(good, tmp_path / "slow.npz")
    argv = ["fly", "--model", str(path), "--waypoint", "1,1", "--connect", "tcp:127.0.0.1:9", "--speed-limit", "3"]
    assert main(argv) != 0
    err = capsys.readouterr().err
    assert "reached 0.80 m/s" in err and "autopilot collect --speed-limit 3" in err and "--force" in err
    assert len(err.strip().splitlines()) == 1 and not list(tmp_path.glob("*.mcap"))
