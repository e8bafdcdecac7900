import numpy as np
import pytest

from autopilot.learning.dataset import load_table, save_table, transitions
from autopilot.learning.presets import cartpole_layout


def table(n=6):
    t = np.arange(n, dtype=float)
    return {
        "x_m": t,
        "xdot_mps": t * 2,
        "theta_rad": t * 0.1,
        "thetadot_radps": -t,
        "force_n": t + 1,
        "episode": np.array([0, 0, 0, 1, 1, 1], dtype=float),
    }


@pytest.mark.parametrize("suffix", [".npz", ".csv"])
def test_round_trip_and_transitions_stay_within_episodes(tmp_path, suffix):
    path = save_table(table(), tmp_path / f"data{suffix}")
    loaded = load_table(path)
    X, A, Xn = transitions(loaded, cartpole_layout())
    assert X.shape == (4, 4) and A.shape == (4, 1)
    assert np.array_equal(X[:, 0], [0, 1, 3, 4]) and np.array_equal(Xn[:, 0], [1, 2, 4, 5])


def test_bad_data_is_reported_with_location(tmp_path):
    t = table()
    t["theta_rad"][4] = np.nan
    with pytest.raises(ValueError, match="row 4 .*theta_rad"):
        transitions(t, cartpole_layout())
    t = table()
    del t["force_n"]
    with pytest.raises(ValueError, match="force_n"):
        transitions(t, cartpole_layout())
    bad = tmp_path / "bad.csv"
    bad.write_text("x_m,force_n\n1,2\n3,abc\n")
    with pytest.raises(ValueError, match="bad.csv:3"):
        load_table(bad)
    with pytest.raises(ValueError, match="unknown data format"):
        load_table(tmp_path / "x.txt") if (tmp_path / "x.txt").write_text("1") else None
