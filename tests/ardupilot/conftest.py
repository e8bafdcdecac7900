"""Flight tests on the real ArduCopter firmware (ArduCopter 4.7 SITL, `sim.ardupilot`).

They need the binary: $ARDUCOPTER_SITL, or ../shared/ardupilot/arducopter beside this checkout.
Without it every test here skips with the reason (a fresh clone passes); CI has it, so they run
there. On ArduPilot's own physics the firmware is free-running (real time); over ours, lockstep.
Each test takes an instance of its own (`instance`): the suite may run them side by side.
"""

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
