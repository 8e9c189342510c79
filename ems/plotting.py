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


def plot_result(result, path) -> Path:
    """Speed, SOC, power split and APU on/off of a simulation result, saved to ``path``."""
    plt = _pyplot()
    t = result.time_s[1:]
    s = result.signals
    fig, axes = plt.subplots(4, 1, sharex=True, figsize=(9, 8.5),
                             gridspec_kw={"height_ratios": [1, 1, 1.4, 0.5]})
    axes[0].plot(t, s["speed_mps"] * 3.6, lw=0.9)
    axes[0].set_ylabel("speed [km/h]")
    axes[0].set_title(f"{result.vehicle} on {result.cycle}, {result.strategy}")
    axes[1].plot(result.time_s, result.soc, lw=1.0)
    axes[1].set_ylabel("SOC [-]")
    axes[2].plot(t, s["bus_power_w"] / 1e3, lw=0.7, label="bus demand")
    axes[2].plot(t, s["battery_power_w"] / 1e3, lw=0.7, label="battery")
    axes[2].plot(t, s["apu_bus_power_w"] / 1e3, lw=1.0, label="APU to bus")
    axes[2].set_ylabel("power [kW]")
    axes[2].legend(loc="upper left", fontsize=8)
    axes[3].step(t, s["apu_on"], where="pre", lw=0.9)
    axes[3].set_ylabel("APU on")
    axes[3].set_xlabel("time [s]")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def plot_dp_comparison(optimal, other, path) -> Path:
    """SOC and APU power of the DP optimum against another run, saved to ``path``."""
    plt = _pyplot()
    fig, axes = plt.subplots(2, 1, sharex=True, figsize=(9, 5.5))
    axes[0].plot(optimal.time_s, optimal.soc, label="DP optimum")
    axes[0].plot(other.time_s, other.soc, label=other.strategy)
    axes[0].set_ylabel("SOC [-]")
    axes[0].legend(fontsize=8)
    axes[0].set_title(f"{optimal.vehicle} on {optimal.cycle}")
    t = optimal.time_s[1:]
    axes[1].plot(t, optimal.signals["apu_power_w"] / 1e3, lw=0.8, label="DP optimum")
    axes[1].plot(t, other.signals["apu_power_w"] / 1e3, lw=0.8, label=other.strategy)
    axes[1].set_ylabel("APU power [kW]")
    axes[1].set_xlabel("time [s]")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
