"""The paper's figures, drawn from experiment results (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

from logs import topics  # noqa: E402


def cartpole_curves(records: list[dict]) -> dict[str, dict[str, list[float]]]:
    """Per selection mode and episode: `success_rate` (fraction of runs that completed the episode
    without violating the pole or track constraints), `failures` (runs that did not), and the
    mean and median final distance to the target (m) over the runs that completed it."""
    out = {}
    for mode in sorted({r["selection"] for r in records}):
        runs = [r["episodes"] for r in records if r["selection"] == mode]
        n_ep = min(len(e) for e in runs)
        success, failures, mean_d, median_d = [], [], [], []
        for k in range(n_ep):
            ok = [run[k] for run in runs if run[k]["success"]]
            success.append(len(ok) / len(runs))
            failures.append(len(runs) - len(ok))
            d = [e["final_distance_m"] for e in ok]
            mean_d.append(float(np.mean(d)) if d else None)  # None: no run completed the episode
            median_d.append(float(np.median(d)) if d else None)
        out[mode] = {
            "runs": len(runs),
            "success_rate": success,
            "failures": failures,
            "final_distance_m_mean": mean_d,
            "final_distance_m_median": median_d,
        }
    return out


def plot_cartpole(records: list[dict], out_dir: Path) -> list[Path]:
    """Figure 2 (success rate per episode) and Figure 3 (log final distance per episode)."""
    curves = cartpole_curves(records)
    runs = {m: sum(r["selection"] == m for r in records) for m in curves}
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for mode, c in curves.items():
        ep = np.arange(1, len(c["success_rate"]) + 1)
        ax.plot(ep, 100 * np.asarray(c["success_rate"]), marker="o", label=f"{mode} ({runs[mode]} runs)")
    ax.set(xlabel="episode", ylabel="success rate (%)", ylim=(-2, 102), title="Extended cart pole: success rate")
    ax.grid(alpha=0.3)
    ax.legend()
    paths.append(out_dir / "fig2_success_rate.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for mode, c in curves.items():
        ep = np.arange(1, len(c["final_distance_m_mean"]) + 1)
        nan = lambda v: [np.nan if x is None else x for x in v]  # noqa: E731
        (line,) = ax.semilogy(ep, nan(c["final_distance_m_mean"]), marker="o", label=f"{mode}, mean")
        ax.semilogy(ep, nan(c["final_distance_m_median"]), ls="--", color=line.get_color(), label=f"{mode}, median")
    ax.axhline(0.01, color="grey", lw=0.8, ls=":")
    ax.axhline(0.001, color="grey", lw=0.8, ls=":")
    ax.set(xlabel="episode", ylabel="final distance to target (m)", title="Extended cart pole: final distance")
    ax.grid(alpha=0.3, which="both")
    ax.legend()
    paths.append(out_dir / "fig3_final_distance.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths


def flight_series(records) -> dict:
    """Vehicle time, x, y, vx, vy (heading frame, m, m/s) and north, east (m) from /state messages
    (x_m/north_m, vx_mps/vn_mps names); `t0` the mission's start (else the first sample), `fence`
    the mission's fence vertices [k, 2] (north, east) or None."""
    t, x, y, vx, vy, heading = [], [], [], [], [], []
    t0, fence = None, None
    for m in records:
        if m.topic == topics.MISSION and m.data.get("event") == "mission" and t0 is None:
            t0 = m.data.get("t_vehicle_s")
        if m.topic == topics.MISSION and m.data.get("event") == "fence" and m.data.get("vertices_ne"):
            fence = np.asarray(m.data["vertices_ne"], dtype=float)
        if m.topic != topics.STATE or m.data.get("t_vehicle_s") is None:
            continue
        v = dict(zip(m.data.get("names", []), m.data.get("values", [])))
        px, py = v.get("x_m", v.get("north_m")), v.get("y_m", v.get("east_m"))
        ux, uy = v.get("vx_mps", v.get("vn_mps")), v.get("vy_mps", v.get("ve_mps"))
        if None in (px, py, ux, uy):
            continue
        t.append(m.data["t_vehicle_s"])
        x.append(px)
        y.append(py)
        vx.append(ux)
        vy.append(uy)
        heading.append(m.data.get("heading_rad", 0.0) if "x_m" in v else 0.0)
    out = {k: np.asarray(v, dtype=float) for k, v in (("t", t), ("x", x), ("y", y), ("vx", vx), ("vy", vy))}
    h = np.asarray(heading, dtype=float)
    out["north"] = np.cos(h) * out["x"] - np.sin(h) * out["y"]  # heading frame -> north, east
    out["east"] = np.sin(h) * out["x"] + np.cos(h) * out["y"]
    out["t0"] = t0 if t0 is not None else (t[0] if t else 0.0)
    out["fence"] = fence
    return out


def speed_limit_of(records) -> float:
    """The speed limit (m/s) of a flight log's last mission (1, the paper's, in logs before it was logged)."""
    missions = [m.data for m in records if m.topic == topics.MISSION and m.data.get("event") == "mission"]
    return float(missions[-1].get("speed_limit_mps", 1.0)) if missions else 1.0


def waypoints_of(records) -> list[tuple[float, float]] | None:
    """The (north, east) waypoints of a flight log's last mission, or None (logs written before
    /mission carried the whole list: the per-event waypoints)."""
    missions = [m.data["waypoints"] for m in records if m.topic == topics.MISSION and m.data.get("waypoints")]
    if missions:
        return [(w[0], w[1]) for w in missions[-1]]
    legacy = [
        (m.data["north_m"], m.data["east_m"])
        for m in records
        if m.topic == topics.MISSION and "north_m" in m.data and "east_m" in m.data
    ]
    return legacy or None


PHASE_COLOURS = (("tab:blue", "accelerating"), ("tab:red", "decelerating"), ("tab:green", "constant speed"))


def plot_flight(s: dict, out_dir: Path, speed_limit_mps: float = 1.0, waypoints=None) -> list[Path]:
    """Figure 4 (the path seen from above, north up, east right, in metres from home, coloured by
    accelerating / decelerating / constant speed, with the waypoints and the fence) and Figure 5
    (position north, east and velocity vx, vy over the time since the mission started, the
    velocity box dotted)."""
    if len(s["t"]) < 3:
        raise ValueError("the log has fewer than 3 state messages with positions and velocities")
    out_dir.mkdir(parents=True, exist_ok=True)
    north = s.get("north", s["x"])
    east = s.get("east", s["y"])
    speed = np.hypot(s["vx"], s["vy"])
    k = min(7, len(speed))  # smooth over ~0.3 s at 25 Hz: the colour shows the trend, not sensor noise
    smooth = np.convolve(np.pad(speed, (k // 2, k - 1 - k // 2), mode="edge"), np.ones(k) / k, mode="valid")
    t = np.asarray(s["t"], dtype=float)
    distinct = np.r_[True, np.diff(t) > 0]  # two states can share a time stamp: no slope between them
    accel = np.interp(t, t[distinct], np.gradient(smooth[distinct], t[distinct])) if distinct.sum() > 1 else 0 * t
    colour = np.where(accel > 0.1, "tab:blue", np.where(accel < -0.1, "tab:red", "tab:green"))
    fig, ax = plt.subplots(figsize=(6, 6))
    for k in range(len(s["t"]) - 1):
        ax.plot(east[k : k + 2], north[k : k + 2], color=colour[k], lw=2)
    for c, label in PHASE_COLOURS:
        ax.plot([], [], color=c, lw=2, label=label)
    if s.get("fence") is not None:
        f = np.vstack([s["fence"], s["fence"][:1]])
        ax.plot(f[:, 1], f[:, 0], color="k", ls="--", lw=1, label="fence")
    if waypoints:
        w = np.asarray(waypoints, dtype=float)
        ax.plot(w[:, 1], w[:, 0], "ks", ms=8, label="waypoints")
        for i, (n, e) in enumerate(w, start=1):
            ax.annotate(str(i), (e, n), textcoords="offset points", xytext=(6, 6))
    ax.plot([0], [0], "k^", ms=8, label="home")
    ax.set(xlabel="east (m)", ylabel="north (m)", title="Path from above (north up)")
    ax.set_aspect("equal")
    ax.grid(alpha=0.3)
    ax.legend(loc="best", fontsize=8)
    paths = [out_dir / "fig4_path.png"]
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    t = s["t"] - s.get("t0", s["t"][0])
    fig, (a1, a2) = plt.subplots(2, 1, figsize=(8, 6), sharex=True)
    a1.plot(t, north, label="north")
    a1.plot(t, east, label="east")
    a1.set(ylabel="position from home (m)")
    a2.plot(t, s["vx"], label="vx (forward)")
    a2.plot(t, s["vy"], label="vy (right)")
    for lim in (speed_limit_mps, -speed_limit_mps):
        a2.axhline(lim, color="k", ls=":", lw=1, label="velocity box" if lim > 0 else None)
    a2.set(xlabel="time since the mission started (s)", ylabel="velocity, heading frame (m/s)")
    for a in (a1, a2):
        a.grid(alpha=0.3)
        a.legend(loc="upper right", fontsize=8)
    paths.append(out_dir / "fig5_position_velocity.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)
    return paths
