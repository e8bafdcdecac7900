"""Flight tests on the real ArduCopter firmware (ArduCopter 4.7 SITL, `sim.ardupilot`).

They need the binary: $ARDUCOPTER_SITL, or ../shared/ardupilot/arducopter beside this checkout.
Without it every test here skips with the reason (a fresh clone passes); CI has it, so they run
there. The firmware is free-running: these tests take real time (about a minute and a half each).
"""

import pytest

from sim.ardupilot import find_arducopter

BINARY, WHY = find_arducopter()


@pytest.fixture(scope="session")
def arducopter_binary():
    if BINARY is None:
        pytest.skip(WHY)
    return BINARY
