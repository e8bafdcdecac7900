"""ArduPilot DataFlash logs without the firmware: the shaping's inverse against a simulated
first-order shaping, the interval means against direct integration, the too-slow message, and
clear errors for files that are not DataFlash logs."""

from pathlib import Path

import numpy as np
import pytest

from autopilot.link.dataflash import read_dataflash
from logs.dataflash import DataflashFlight, _interval_means, shaping_input_rad, too_slow
from logs.training_source import samples_from_log


def test_the_shaping_inverse_recovers_the_input_of_a_first_order_shaping():
    """ArduCopter's input shaping in its linear range: target' = (input - target) / tc, simulated at
    the 400 Hz loop rate (explicit Euler, as the controller integrates it); the inverse recovers the
    smooth input from the shaped target alone."""
    tc, dt = 0.15, 1 / 400
    t = np.arange(0.0, 20.0, dt)
    rng = np.random.default_rng(0)
    knots = rng.uniform(-0.15, 0.15, 41)
    u = np.interp(t, np.linspace(0, 20, 41), knots)  # a pilot's ramps
    target = np.zeros_like(t)
    for k in range(1, len(t)):
        target[k] = target[k - 1] + dt * (u[k - 1] - target[k - 1]) / tc
    recovered = shaping_input_rad(t, target, tc)
    assert np.max(np.abs(recovered[5:-5] - u[5:-5])) < 0.01 * np.max(np.abs(u))
    assert np.max(np.abs(target - u)) > 0.1 * np.max(np.abs(u))  # the shaped target itself is not the input
    assert np.array_equal(shaping_input_rad(t, target, 0.0), target)  # no shaping (ATC_RATE_FF_ENAB 0)


def test_interval_means_match_direct_integration():
    t = np.linspace(0.0, 2.0, 801)
    y = np.sin(3 * t) + t
    grid, dt = np.array([0.1, 0.5, 1.23]), 0.04
    direct = [np.mean(np.sin(3 * s) + s) for s in (np.linspace(g, g + dt, 10001) for g in grid)]
    assert _interval_means(t, y, grid, dt) == pytest.approx(direct, abs=1e-5)


def _flight(rates_hz: dict[str, float], bitmask: int = 176126) -> DataflashFlight:
    flight = DataflashFlight(Path("00000007.BIN"), params={"LOG_BITMASK": bitmask})
    for kind, hz in rates_hz.items():
        flight.series[kind] = {"t_s": np.arange(0.0, 10.0, 1.0 / hz)}
    return flight


def test_a_log_too_slow_for_the_model_says_so_in_one_line_with_the_bitmask_that_fixes_it():
    why = too_slow(_flight({"ANG": 10.0, "RATE": 10.0, "XKF1": 10.0}))
    assert why is not None and "\n" not in why
    assert "00000007.BIN" in why and "ANG at 10 Hz (needs 100)" in why and "XKF1 at 10 Hz" in why
    assert "LOG_BITMASK to 176127" in why and "ATTITUDE_FAST" in why
    assert too_slow(_flight({"ANG": 400.0, "RATE": 400.0, "XKF1": 25.0}, bitmask=176127)) is None
    assert "ANG at 400 Hz" not in (too_slow(_flight({"ANG": 400.0, "RATE": 400.0, "XKF1": 10.0})) or "")


def test_a_file_that_is_not_a_dataflash_log_is_refused_clearly(tmp_path):
    with pytest.raises(ValueError, match="no such log file"):
        list(read_dataflash(tmp_path / "missing.BIN", ["ATT"]))
    garbage = tmp_path / "garbage.BIN"
    garbage.write_bytes(np.random.default_rng(1).bytes(50_000))
    with pytest.raises(ValueError, match="garbage.BIN"):
        samples_from_log(garbage)
    empty = tmp_path / "empty.bin"
    empty.write_bytes(b"")
    with pytest.raises(ValueError, match="empty.bin"):
        samples_from_log(empty)
