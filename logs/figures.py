"""The paper's figures, drawn from experiment results (matplotlib, headless)."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402


def cartpole_curves(records: list[dict]) -> dict[str, dict[str, list[float]]]:
    """Per selection mode: success rate (%) per episode, and the mean and median final distance
    to the target (m) over the runs that completed that episode."""
    out = {}
    for mode in sorted({r["selection"] for r in records}):
        runs = [r["episodes"] for r in records if r["selection"] == mode]
        n_ep = min(len(e) for e in runs)
        success, mean_d, median_d = [], [], []
        for k in range(n_ep):
            ok = [run[k] for run in runs if run[k]["success"]]
            success.append(100.0 * len(ok) / len(runs))
            d = [e["final_distance_m"] for e in ok]
            mean_d.append(float(np.mean(d)) if d else None)  # None: no run completed the episode
            median_d.append(float(np.median(d)) if d else None)
        out[mode] = {"success_rate_pct": success, "final_distance_mean_m": mean_d, "final_distance_median_m": median_d}
    return out


def plot_cartpole(records: list[dict], out_dir: Path) -> list[Path]:
    """Figure 2 (success rate per episode) and Figure 3 (log final distance per episode)."""
    curves = cartpole_curves(records)
    runs = {m: sum(r["selection"] == m for r in records) for m in curves}
    out_dir.mkdir(parents=True, exist_ok=True)
    paths = []
    fig, ax = plt.subplots(figsize=(6, 4))
    for mode, c in curves.items():
        ep = np.arange(1, len(c["success_rate_pct"]) + 1)
        ax.plot(ep, c["success_rate_pct"], marker="o", label=f"{mode} ({runs[mode]} runs)")
    ax.set(xlabel="episode", ylabel="success rate (%)", ylim=(-2, 102), title="Extended cart pole: success rate")
    ax.grid(alpha=0.3)
    ax.legend()
    paths.append(out_dir / "fig2_success_rate.png")
    fig.tight_layout()
    fig.savefig(paths[-1], dpi=120)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(6, 4))
    for mode, c in curves.items():
        ep = np.arange(1, len(c["final_distance_mean_m"]) + 1)
        nan = lambda v: [np.nan if x is None else x for x in v]  # noqa: E731
        (line,) = ax.semilogy(ep, nan(c["final_distance_mean_m"]), marker="o", label=f"{mode}, mean")
        ax.semilogy(ep, nan(c["final_distance_median_m"]), ls="--", color=line.get_color(), label=f"{mode}, median")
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
