import json

import numpy as np
import pytest

from autopilot.learning.dynamics import train_dynamics
from autopilot.learning.fitc import FitcSettings
from autopilot.learning.model_file import ModelFileError, load_model, save_model
from autopilot.learning.presets import cartpole_layout


def small_model():
    rng = np.random.default_rng(0)
    X = rng.normal(size=(60, 4)) * 0.2
    A = rng.uniform(-10, 10, size=(60, 1))
    Xn = X + 0.02 * np.column_stack([X[:, 1], A[:, 0] * 0.9, X[:, 3], -A[:, 0] * 1.4 + 15 * X[:, 2]])
    return train_dynamics(cartpole_layout("manual"), X, A, Xn, FitcSettings(num_restarts=2))


def test_round_trip_gives_identical_predictions(tmp_path):
    model = small_model()
    path = save_model(model, tmp_path / "model.npz")
    loaded = load_model(path)
    assert loaded.layout == model.layout
    rng = np.random.default_rng(1)
    X, A = rng.normal(size=(10, 4)) * 0.2, rng.uniform(-10, 10, size=(10, 1))
    for a, b in zip(model.linearize(X, A), loaded.linearize(X, A)):
        assert np.array_equal(a, b)
    assert np.array_equal(model.std(X, A), loaded.std(X, A))
    assert np.array_equal(model.data_min, loaded.data_min)


def test_malformed_and_foreign_files_give_clear_errors(tmp_path):
    garbage = tmp_path / "garbage.npz"
    garbage.write_bytes(b"not a zip file at all")
    with pytest.raises(ModelFileError, match="not a model file"):
        load_model(garbage)
    foreign = tmp_path / "foreign.npz"
    np.savez(foreign, weights=np.zeros(3))
    with pytest.raises(ModelFileError, match="no header"):
        load_model(foreign)
    other = tmp_path / "other.npz"
    np.savez(other, header=np.frombuffer(json.dumps({"format": "x"}).encode(), dtype=np.uint8))
    with pytest.raises(ModelFileError, match="not an autopilot dynamics model"):
        load_model(other)
    with pytest.raises(ModelFileError, match="no such"):
        load_model(tmp_path / "missing.npz")
    # a valid file with one array removed
    path = save_model(small_model(), tmp_path / "m.npz")
    with np.load(path) as z:
        parts = {k: z[k] for k in z.files if k != "gp0/mean_weights"}
    np.savez(tmp_path / "broken.npz", **parts)
    with pytest.raises(ModelFileError, match="malformed"):
        load_model(tmp_path / "broken.npz")
