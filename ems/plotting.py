"""Plots, drawn with matplotlib's non-interactive Agg backend (works headless)."""

from __future__ import annotations

from pathlib import Path


def _pyplot():
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    return plt


def plot_cycle(cycle, path) -> Path:
    """Speed (and gear, where the cycle has one) over time, saved to ``path``."""
    plt = _pyplot()
    rows = 2 if cycle.gear is not None else 1
    fig, axes = plt.subplots(rows, 1, sharex=True, figsize=(9, 2.6 * rows + 0.6), squeeze=False)
    ax = axes[0, 0]
    ax.plot(cycle.time_s, cycle.speed_mps * 3.6, lw=1.0)
    ax.set_ylabel("speed [km/h]")
    ax.set_title(f"{cycle.name}: {cycle.duration_s:.0f} s, {cycle.distance_m / 1000:.2f} km")
    for label, start, _ in cycle.phases()[1:]:
        ax.axvline(start, color="0.6", lw=0.6, ls="--")
    if cycle.gear is not None:
        axes[1, 0].step(cycle.time_s, cycle.gear, where="pre", lw=0.8)
        axes[1, 0].set_ylabel("gear [-]")
    axes[-1, 0].set_xlabel("time [s]")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
