import pytest

from logs.figures import cartpole_curves, plot_cartpole


def record(mode, seed, outcomes):
    return {
        "selection": mode,
        "seed": seed,
        "episodes": [{"episode": k + 1, "success": ok, "final_distance_m": d} for k, (ok, d) in enumerate(outcomes)],
    }


def test_curves_and_figures(tmp_path):
    records = [
        record("ard", 0, [(False, 1.0), (True, 0.01), (True, 0.001)]),
        record("ard", 1, [(True, 0.1), (True, 0.03), (True, 0.003)]),
        record("manual", 0, [(True, 0.02), (True, 0.002), (True, 0.0002)]),
    ]
    curves = cartpole_curves(records)
    assert curves["ard"]["success_rate"] == [0.5, 1.0, 1.0] and curves["ard"]["failures"] == [1, 0, 0]
    assert curves["ard"]["final_distance_m_mean"][0] == 0.1  # failed runs do not count
    assert curves["manual"]["final_distance_m_median"][2] == 0.0002
    paths = plot_cartpole(records, tmp_path)
    assert [p.name for p in paths] == ["fig2_success_rate.png", "fig3_final_distance.png"]
    for p in paths:
        assert p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and p.stat().st_size > 10_000


def test_flight_figures_are_north_up_with_the_fence_and_time_since_the_mission_started(tmp_path):
    import math

    from logs.figures import flight_series, plot_flight
    from logs.reader import LogMessage

    names = ["roll_rad", "pitch_rad", "roll_rate_radps", "pitch_rate_radps", "vx_mps", "vy_mps", "x_m", "y_m"]
    fence = [[-3.0, -3.0], [3.0, -3.0], [3.0, 3.0], [-3.0, 3.0]]
    recs = [
        LogMessage("/mission", 0, 0, {"event": "fence", "t_vehicle_s": 5.0, "vertices_ne": fence}),
        LogMessage("/mission", 0, 0, {"event": "mission", "t_vehicle_s": 10.0}),
    ]
    for k in range(50):  # heading east: forward (x) is east
        v = [0, 0, 0, 0, 1.0, 0.0, 0.04 * k, 0.0]
        recs.append(
            LogMessage(
                "/state",
                0,
                0,
                {"t_vehicle_s": 10.0 + 0.04 * k, "names": names, "values": v, "heading_rad": math.pi / 2},
            )
        )
    s = flight_series(recs)
    assert s["east"][-1] == pytest.approx(1.96) and abs(s["north"][-1]) < 1e-9
    assert s["t0"] == 10.0 and s["fence"].shape == (4, 2)
    paths = plot_flight(s, tmp_path, 1.0, [(0.0, 2.0)])
    assert [p.name for p in paths] == ["fig4_path.png", "fig5_position_velocity.png"]


def test_two_states_with_one_time_stamp_draw_the_path_without_a_warning(tmp_path):
    import warnings

    import numpy as np

    from logs.figures import plot_flight

    t = np.r_[np.arange(20) * 0.04, 0.76, np.arange(20, 40) * 0.04]  # the state at 0.76 s twice
    v = np.minimum(t, 1.0)
    s = {"t": t, "x": 0.5 * t**2, "y": 0 * t, "vx": v, "vy": 0 * t, "t0": 0.0}
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        paths = plot_flight(s, tmp_path, 1.0)
    assert [p.name for p in paths] == ["fig4_path.png", "fig5_position_velocity.png"]
