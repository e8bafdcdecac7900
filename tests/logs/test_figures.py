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
