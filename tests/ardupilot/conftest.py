"""Flight tests on the real ArduCopter firmware (ArduCopter 4.7 SITL, `sim.ardupilot`).

They need the binary: $ARDUCOPTER_SITL, or ../shared/ardupilot/arducopter beside this checkout.
Without it every test here skips with the reason (a fresh clone passes); CI has it, so they run
there. On ArduPilot's own physics the firmware is free-running (real time); over ours, lockstep.
Each test takes an instance of its own (`instance`): the suite may run them side by side.
"""

import hashlib
from pathlib import Path

import pytest

from sim.ardupilot import find_arducopter, reserve_instance

BINARY, WHY = find_arducopter()


@pytest.fixture(scope="session")
def arducopter_binary():
    if BINARY is None:
        pytest.skip(WHY)
    return BINARY


@pytest.fixture
def instance():
    """An ArduCopter SITL instance number (its ports 5760 + 10 N, 9002 + 10 N) that no other test or
    job on this machine holds until the test ends."""
    with reserve_instance() as n:
        yield n


@pytest.fixture(scope="session")
def trained(tmp_path_factory, worker_id):
    """`trained(data, flip_pitch=False, restarts=3)`: the default quadrotor model from a committed
    ArduCopter collection (`flip_pitch`: the pitch target negated, a model with the wrong sign of the
    pitch effectiveness). Each model is trained once per run and shared by the tests and workers
    that ask for it (the run's directory, a file lock): a training takes 6-8 s of CPU."""
    from filelock import FileLock

    from autopilot.companion.training import settings_for, train_and_check
    from autopilot.learning.dataset import load_table
    from autopilot.learning.model_file import load_model, save_model
    from autopilot.learning.presets import quadrotor_layout

    shared = tmp_path_factory.getbasetemp() if worker_id == "master" else tmp_path_factory.getbasetemp().parent

    def train(data: Path, flip_pitch: bool = False, restarts: int = 3):
        key = hashlib.sha256(Path(data).read_bytes() + f"{flip_pitch}{restarts}".encode()).hexdigest()[:16]
        path = shared / f"ardupilot_model_{key}.npz"
        with FileLock(str(path) + ".lock"):
            if not path.is_file():
                table = load_table(data)
                if flip_pitch:
                    table["pitch_target_rad"] = -table["pitch_target_rad"]
                model, _ = train_and_check(table, quadrotor_layout(), settings_for("quadrotor", num_restarts=restarts))
                save_model(model, path)
        return load_model(path)

    return train
