import numpy as np

from autopilot.cli import main
from autopilot.demo import random_force_episodes
from autopilot.learning.dataset import save_table
from autopilot.learning.model_file import load_model
from sim.cartpole import CartPoleEnv


def test_help_lists_commands(capsys):
    try:
        main(["--help"])
    except SystemExit as e:
        assert e.code == 0
    out = capsys.readouterr().out
    assert "demo" in out and "train" in out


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
