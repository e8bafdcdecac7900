import numpy as np
import pytest

from autopilot.cli import main
from autopilot.experiments.cartpole import random_force_episodes
from autopilot.learning.dataset import save_table
from autopilot.learning.model_file import load_model
from sim.cartpole import CartPoleEnv


def test_help_lists_commands(capsys):
    try:
        main(["--help"])
    except SystemExit as e:
        assert e.code == 0
    out = capsys.readouterr().out
    listed = {line.split()[0] for line in out.splitlines() if line.startswith("    ") and line[4] != " "}
    assert listed == {"demo", "train", "sim", "collect", "fly", "logs", "signing"}


def test_train_from_csv_writes_a_model_that_predicts(tmp_path, capsys):
    S, U = random_force_episodes(CartPoleEnv(), 12, seed=3)
    cols = {name: np.concatenate([s[:, i] for s in S]) for i, name in enumerate(CartPoleEnv.state_names)}
    cols["force_n"] = np.concatenate([u[:, 0] for u in U])
    cols["episode"] = np.concatenate([np.full(len(s), k) for k, s in enumerate(S)])
    data = save_table(cols, tmp_path / "cartpole.csv")
    rc = main(["train", str(data), "--out", str(tmp_path / "model.npz"), "--restarts", "2"])
    assert rc == 0
    out = capsys.readouterr().out
    assert "held-out open-loop RMSE" in out
    model = load_model(tmp_path / "model.npz")
    x = S[0][0]
    assert np.all(np.isfinite(model.step(x, [1.0])))


def test_train_reports_bad_input_in_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("x_m,xdot_mps\n1,2\n")
    rc = main(["train", str(bad), "--out", str(tmp_path / "m.npz")])
    assert rc == 2
    assert "error" in capsys.readouterr().err


def test_sim_options_parse_into_settings_and_bad_ones_are_refused():
    import argparse

    from autopilot.cli import sim
    from sim.command import settings_from_args

    parser = argparse.ArgumentParser()
    sim.add_parser(parser.add_subparsers(dest="command"))
    args = parser.parse_args(
        [
            "sim",
            "--link",
            "udpin:127.0.0.1:0",
            "--speedup",
            "3",
            "--lockstep",
            "--wind",
            "1,2",
            "--gust",
            "0.5",
            "--noise",
            "0.1,0.05,0.01",
            "--loss",
            "0.1",
            "--latency",
            "0.02",
            "--outage",
            "10,2",
            "--signing-passphrase",
            "pw",
            "--controller-hz",
            "200",
        ]
    )
    s = settings_from_args(args)
    assert s.lockstep and s.speedup == 3 and s.wind.east_mps == 2 and s.noise.attitude_rad == 0.01
    assert s.link_faults[0].down(11.0) and not s.link_faults[0].down(12.5) and len(s.signing_key) == 32
    bad = parser.parse_args(["sim", "--wind", "north"])
    with pytest.raises(ValueError, match="--wind"):
        settings_from_args(bad)
    assert main(["sim", "--link", "ftp:1.2.3.4:5"]) == 2


def test_fly_lockstep_plans_without_the_wall_clock_budget_and_is_off_by_default():
    import argparse

    from autopilot.cli import flight

    parser = argparse.ArgumentParser()
    flight.add_parser(parser.add_subparsers(dest="command"))
    plain = flight.settings_from_args(parser.parse_args(["fly", "--model", "m.npz"]))
    lockstep = flight.settings_from_args(parser.parse_args(["fly", "--model", "m.npz", "--lockstep"]))
    assert not plain.lockstep and lockstep.lockstep
    assert not flight.settings_from_args(parser.parse_args(["collect"])).lockstep


def test_negative_comma_values_are_values_not_options():
    from autopilot.argv import join_negative_values
    from autopilot.cli import COMMA_OPTIONS

    argv = ["fly", "--waypoint", "-2,3", "--waypoint", "2,-3", "--fence", "-3,3,-4,4", "--heading", "-5"]
    assert join_negative_values(argv, COMMA_OPTIONS) == [
        "fly",
        "--waypoint=-2,3",
        "--waypoint",
        "2,-3",
        "--fence=-3,3,-4,4",
        "--heading",
        "-5",
    ]
