"""Plots that return a :class:`matplotlib.figure.Figure` and leave pyplot alone.

Every ``plot_*`` function draws into the axes it is given (``ax=`` or
``axes=``) or into a new ``Figure`` created without pyplot's global state, and
returns that figure. Nothing here calls ``matplotlib.use`` or ``pyplot``: in a
notebook the figure shows inline (the last expression of a cell, or
``display(fig)``), a script saves it with :func:`save_figure`, and the
user's backend is never changed.

Style: every axis carries its unit in brackets, legends list the series in
the order of the tables they come from, and every series has its own colour
(:func:`series_colors` moves to a 20- and then a 40-colour qualitative
palette when ten are not enough). matplotlib is imported inside the
functions, so ``import ems.plotting`` costs nothing.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

#: Resolution of saved raster figures [dots per inch].
DEFAULT_DPI = 150
#: Colour of infeasible steps and parameter sets.
INFEASIBLE_COLOR = "tab:red"


# ------------------------------------------------------------------ helpers
def new_figure(figsize=(9.0, 4.0), nrows=1, ncols=1, **subplot_kw):
    """A ``Figure`` and its axes array, made without pyplot (no global figure list).

    Parameters
    ----------
    figsize : (float, float)
        Size [in].
    nrows, ncols : int
        Grid of axes.
    **subplot_kw
        Passed to :meth:`Figure.subplots` (``sharex``, ``gridspec_kw``, ...).

    Returns
    -------
    fig : Figure
    axes : ndarray of Axes, shape (nrows, ncols)
    """
    from matplotlib.figure import Figure
    _notebook_display(Figure)
    fig = Figure(figsize=figsize, layout="constrained")
    axes = fig.subplots(nrows, ncols, squeeze=False, **subplot_kw)
    return fig, axes


def _notebook_display(figure_type):
    """In a Jupyter kernel, let a returned Figure show inline (as PNG) without pyplot.

    IPython registers its Figure formatter only once pyplot has activated the
    inline backend; a notebook that only calls ``ems.plotting`` would print
    ``<Figure size ...>``. Registering the formatter touches IPython's display,
    not matplotlib's backend.
    """
    import sys
    ipython = sys.modules.get("IPython")
    shell = ipython.get_ipython() if ipython is not None else None
    if shell is None or not hasattr(shell, "kernel"):
        return
    png = shell.display_formatter.formatters["image/png"]
    try:
        png.lookup_by_type(figure_type)
        return
    except KeyError:
        pass
    from IPython.core.pylabtools import print_figure
    png.for_type(figure_type, lambda fig: print_figure(fig, "png", bbox_inches="tight"))


def _checked_axes(ax, count=None, name="ax"):
    """``ax`` if it is a matplotlib Axes (or ``count`` of them), else a clear EmsInputError."""
    from ems.errors import EmsInputError

    def is_axes(a):
        return hasattr(a, "figure") and hasattr(a, "plot") and hasattr(a, "set_xlabel")
    if count is None:
        if not is_axes(ax):
            raise EmsInputError(f"expected a matplotlib Axes (fig, ax = plt.subplots()), got "
                                f"{type(ax).__name__}", parameter=name)
        return ax
    try:
        axes = list(ax)
    except TypeError:
        axes = None
    if axes is None or len(axes) != count or not all(is_axes(a) for a in axes):
        raise EmsInputError(f"expected a sequence of {count} matplotlib Axes, got "
                            f"{type(ax).__name__}", parameter=name)
    return axes


def _single_axes(ax, figsize):
    if ax is not None:
        ax = _checked_axes(ax)
        return ax.figure, ax
    fig, axes = new_figure(figsize)
    return fig, axes[0, 0]


def save_figure(fig, path, dpi: int = DEFAULT_DPI, **savefig_kw) -> Path:
    """Write ``fig`` to ``path`` in the format its suffix names, atomically.

    Parameters
    ----------
    fig : Figure
        Returned by any ``plot_*`` function.
    path : str or Path
        Any format matplotlib writes (``.png``, ``.svg``, ``.pdf``, ``.jpg``, ...).
    dpi : int
        Resolution of raster formats [dots per inch]; default 150.
    **savefig_kw
        Passed to :meth:`Figure.savefig`.

    Returns
    -------
    Path
    """
    from ems.errors import EmsInputError
    if not hasattr(fig, "savefig") or not hasattr(fig, "canvas"):
        raise EmsInputError(f"expected a matplotlib Figure (what the plot_* functions return), "
                            f"got {type(fig).__name__}", parameter="fig")
    path = Path(path)
    if path.is_dir():
        raise EmsInputError(f"{path} is a folder; give a file name", parameter="path")
    if not path.parent.is_dir():
        raise EmsInputError(f"folder {path.parent} does not exist; create it first",
                            parameter="path")
    formats = fig.canvas.get_supported_filetypes()
    suffix = path.suffix.lower().lstrip(".")
    if suffix not in formats:
        raise EmsInputError(f"cannot write a figure as '{path.suffix or path.name}': formats are "
                            + ", ".join(f".{f}" for f in sorted(formats)), source=str(path),
                            parameter="plot")
    if not dpi > 0:
        raise EmsInputError(f"dpi must be > 0, got {dpi}", parameter="dpi")
    from ems.limits import check_plot_pixels
    check_plot_pixels(*fig.get_size_inches(), dpi, path.suffix)  # before drawing GiBs
    savefig_kw.setdefault("bbox_inches", "tight")
    from ems import io_safety
    with io_safety.atomic_path(path) as tmp:  # a crash never leaves half a file
        fig.savefig(tmp, dpi=dpi, format=suffix, **savefig_kw)
    return path


def series_colors(n: int) -> list:
    """``n`` distinct colours: tab10 up to 10, tab20 up to 20, then tab20 + tab20b + tab20c.

    Beyond 60 series colours come from evenly spaced points of ``turbo``
    (still distinct, no longer qualitative).
    """
    import matplotlib
    if n <= 10:
        return list(matplotlib.colormaps["tab10"].colors[:n])
    if n <= 20:
        return list(matplotlib.colormaps["tab20"].colors[:n])
    pool = [c for name in ("tab20", "tab20b", "tab20c") for c in matplotlib.colormaps[name].colors]
    if n <= len(pool):
        return pool[:n]
    return [matplotlib.colormaps["turbo"](x) for x in np.linspace(0, 1, n)]


def apu_label(result) -> str:
    """What a result's APU is: ``"fuel cell"``, ``"genset"``, ``"engine"`` or ``"APU"``."""
    if "h2_g" in result.kpis:
        return "fuel cell"
    if result.strategy == "engine":
        return "engine"
    if "fuel_kg" in result.kpis:
        return "genset"
    return "APU"


def mark_infeasible(ax, time_s, codes, label="infeasible step"):
    """Shade the intervals whose feasibility code is not 0 (step k is (t[k-1], t[k]]).

    Returns the number of infeasible steps marked.
    """
    codes = np.asarray(codes)
    bad = np.flatnonzero(codes != 0)
    if bad.size == 0:
        return 0
    t = np.asarray(time_s, dtype=float)
    # Merge consecutive steps into spans so a long infeasible stretch is one patch.
    starts = bad[np.r_[True, np.diff(bad) > 1]]
    ends = bad[np.r_[np.diff(bad) > 1, True]]
    for i, (a, b) in enumerate(zip(starts, ends)):
        ax.axvspan(t[a], t[b + 1], color=INFEASIBLE_COLOR, alpha=0.25, lw=0,
                   label=label if i == 0 else None)
    return int(bad.size)


# ------------------------------------------------------------- time series
def plot_cycle(cycle, ax=None):
    """Speed (and gear, where the cycle has one) over time.

    Parameters
    ----------
    cycle : DriveCycle
    ax : Axes, optional
        Draw the speed into these axes (the gear is then left out); default a
        new figure with a gear panel when the cycle has gears.

    Returns
    -------
    Figure
    """
    if ax is None:
        rows = 2 if cycle.gear is not None else 1
        fig, axes = new_figure((9, 2.6 * rows + 0.6), rows, 1, sharex=True)
        ax, gear_ax = axes[0, 0], (axes[1, 0] if rows == 2 else None)
    else:
        ax = _checked_axes(ax)
        fig, gear_ax = ax.figure, None
    ax.plot(cycle.time_s, cycle.speed_mps * 3.6, lw=1.0, color="C0", label="speed")
    ax.set_ylabel("speed [km/h]")
    ax.set_title(f"{cycle.name}: {cycle.duration_s:.0f} s, {cycle.distance_m / 1000:.2f} km")
    for _label, start, _ in cycle.phases()[1:]:
        ax.axvline(start, color="0.6", lw=0.6, ls="--")
    if gear_ax is not None:
        gear_ax.step(cycle.time_s, cycle.gear, where="pre", lw=0.8, color="C1")
        gear_ax.set_ylabel("gear [-]")
        gear_ax.set_xlabel("time [s]")
    else:
        ax.set_xlabel("time [s]")
    return fig


def plot_result(result, axes=None):
    """Speed, SOC, power split and APU on/off of a simulation result.

    Infeasible steps are shaded red in every panel. The APU is named as the
    vehicle has it ("fuel cell" or "genset").

    Parameters
    ----------
    result : Result
    axes : sequence of 4 Axes, optional
        Speed, SOC, power, APU on; default a new figure.

    Returns
    -------
    Figure
    """
    if axes is None:
        fig, grid = new_figure((9, 8.5), 4, 1, sharex=True,
                               gridspec_kw={"height_ratios": [1, 1, 1.4, 0.5]})
        axes = list(grid[:, 0])
    else:
        axes = _checked_axes(axes, 4, "axes")
        fig = axes[0].figure
    t = result.time_s[1:]
    s = result.signals
    apu = apu_label(result)
    axes[0].plot(t, s["speed_mps"] * 3.6, lw=0.9, color="C0")
    axes[0].set_ylabel("speed [km/h]")
    axes[0].set_title(f"{result.vehicle} on {result.cycle}, {result.strategy}")
    axes[1].plot(result.time_s, result.soc, lw=1.0, color="C0")
    axes[1].set_ylabel("SOC [-]")
    axes[2].plot(t, s["bus_power_w"] / 1e3, lw=0.7, color="C0", label="bus demand")
    axes[2].plot(t, s["battery_power_w"] / 1e3, lw=0.7, color="C1", label="battery")
    axes[2].plot(t, s["apu_bus_power_w"] / 1e3, lw=1.0, color="C2", label=f"{apu} to bus")
    axes[2].set_ylabel("power [kW]")
    axes[3].step(t, s["apu_on"], where="pre", lw=0.9, color="C2")
    axes[3].set_ylabel(f"{apu} on [-]")
    axes[3].set_ylim(-0.1, 1.1)
    axes[3].set_xlabel("time [s]")
    marked = [mark_infeasible(a, result.time_s, result.codes) for a in axes]
    axes[2].legend(loc="upper left", fontsize=8)
    if marked[0]:
        axes[0].legend(loc="upper left", fontsize=8)
    return fig


def plot_dp_comparison(optimal, other, axes=None, optimal_label="DP optimum"):
    """SOC and APU power of a DP optimum against another run of the same cycle.

    For the headline gap pass the DP re-solved at ``other``'s final SOC
    (``ems dp --compare S --plot F`` does).

    Parameters
    ----------
    optimal, other : Result
    axes : sequence of 2 Axes, optional
    optimal_label : str
        Legend entry of the optimum (e.g. "DP at equal final SOC").

    Returns
    -------
    Figure
    """
    if axes is None:
        fig, grid = new_figure((9, 5.5), 2, 1, sharex=True)
        axes = list(grid[:, 0])
    else:
        axes = _checked_axes(axes, 2, "axes")
        fig = axes[0].figure
    apu = apu_label(optimal)
    axes[0].plot(optimal.time_s, optimal.soc, color="k", lw=1.4, label=optimal_label)
    axes[0].plot(other.time_s, other.soc, color="C0", lw=1.0, label=other.strategy)
    axes[0].set_ylabel("SOC [-]")
    axes[0].set_title(f"{optimal.vehicle} on {optimal.cycle}")
    t = optimal.time_s[1:]
    axes[1].plot(t, optimal.signals["apu_power_w"] / 1e3, color="k", lw=0.8, label=optimal_label)
    axes[1].plot(other.time_s[1:], other.signals["apu_power_w"] / 1e3, color="C0", lw=0.8,
                 label=other.strategy)
    axes[1].set_ylabel(f"{apu} power [kW]")
    axes[1].set_xlabel("time [s]")
    for a in axes:
        mark_infeasible(a, other.time_s, other.codes, label=f"{other.strategy} infeasible")
    axes[0].legend(fontsize=8)
    return fig


def plot_soc_traces(traces, ax=None, title=None):
    """SOC over time of several runs, one colour each, in the order given.

    Parameters
    ----------
    traces : sequence of (label, time_s, soc)
        Time [s] and SOC [-] arrays of equal length.
    ax : Axes, optional
    title : str, optional

    Returns
    -------
    Figure
    """
    fig, ax = _single_axes(ax, (9, 3.5))
    for (label, t, soc), color in zip(traces, series_colors(len(traces))):
        ax.plot(t, soc, lw=1.6 if label.lower().startswith("dp") else 0.9, color=color,
                label=label)
    ax.set_xlabel("time [s]")
    ax.set_ylabel("SOC [-]")
    if title:
        ax.set_title(title)
    ax.legend(fontsize=7, ncol=3)
    return fig


# ------------------------------------------------------------------ bench
def _is_bound(row) -> bool:
    return str(row.get("strategy", "")).lower().startswith(("dp", "convex"))


def _strategy_name(row) -> str:
    # Registry name: the tidy rows hold it in `strategy`; older labels read "ecms (s=3.6)".
    return str(row["strategy"]).split(" ")[0]


def plot_gap_to_dp(rows, ax=None):
    """Gap to the DP at equal final SOC, per (vehicle, cycle), as labelled horizontal bars.

    Bars are grouped by (vehicle, cycle) in the table's order and sorted by
    gap inside each group; each carries its value. The gap axis is
    symmetric-log (linear within 1 %), so 0.1 % and 150 % gaps are both
    readable. Colours and legend follow the strategies' order in ``rows``.

    Parameters
    ----------
    rows : list of dict
        Benchmark rows (``vehicle``, ``cycle``, ``strategy``, ``gap_percent``).
    ax : Axes, optional

    Returns
    -------
    Figure
    """
    gaps = [r for r in rows if r.get("gap_percent") is not None and not _is_bound(r)
            and np.isfinite(r["gap_percent"])]
    names = list(dict.fromkeys(_strategy_name(r) for r in gaps))
    groups = list(dict.fromkeys((r["vehicle"], r["cycle"]) for r in gaps))
    color = dict(zip(names, series_colors(len(names))))
    n_bars = len(gaps) + 2 * len(groups)
    fig, ax = _single_axes(ax, (9, 0.28 * n_bars + 1.5))
    y, ticks, ticklabels, seen = 0, [], [], set()
    for vehicle, cycle in groups:
        block = sorted((r for r in gaps if (r["vehicle"], r["cycle"]) == (vehicle, cycle)),
                       key=lambda r: r["gap_percent"])
        # Group header on its own row, inside the axes (x in axes fraction, y in rows).
        ax.text(0.005, y, f"{vehicle} on {cycle}", transform=ax.get_yaxis_transform(),
                ha="left", va="center", fontsize=8, fontweight="bold")
        y += 1
        for r in block:
            name = _strategy_name(r)
            ax.barh(y, r["gap_percent"], color=color[name], height=0.8,
                    label=name if name not in seen else None)
            seen.add(name)
            ax.annotate(f"{r['gap_percent']:+.2f} %", (r["gap_percent"], y),
                        xytext=(3 if r["gap_percent"] >= 0 else -3, 0),
                        textcoords="offset points", va="center",
                        ha="left" if r["gap_percent"] >= 0 else "right", fontsize=7)
            ticks.append(y)
            ticklabels.append(name)
            y += 1
        y += 1
    ax.set_yticks(ticks, ticklabels, fontsize=7)
    ax.invert_yaxis()
    ax.set_xscale("symlog", linthresh=1.0)
    ax.axvline(0, color="0.3", lw=0.6)
    ax.set_xlabel("gap to DP at equal final SOC [%] (symmetric log, linear within ±1 %)")
    if gaps:
        top = max(abs(r["gap_percent"]) for r in gaps)
        ax.set_xlim(min(-0.5, 1.5 * min(r["gap_percent"] for r in gaps)), max(2.0, 3.0 * top))
        # Legend in the strategies' table order, not the sorted bar order.
        handles = {h.get_label(): h for h in ax.get_legend_handles_labels()[0]}
        # Outside the axes: inside it would hide the longest bars and their labels.
        ax.legend([handles[n] for n in names], names, fontsize=7, loc="upper left",
                  bbox_to_anchor=(1.01, 1.0), title="strategy", title_fontsize=7)
    else:
        ax.text(0.5, 0.5, "no gap to plot", transform=ax.transAxes, ha="center")
    return fig


# ------------------------------------------------------------------ sweeps
def _edges(centres) -> np.ndarray:
    """Cell edges around ascending centres (midpoints; end cells mirrored)."""
    c = np.asarray(centres, dtype=float)
    if c.size == 1:
        half = 0.5 * abs(c[0]) if c[0] != 0 else 0.5
        return np.array([c[0] - half, c[0] + half])
    mid = 0.5 * (c[1:] + c[:-1])
    return np.concatenate(([c[0] - (mid[0] - c[0])], mid, [c[-1] + (c[-1] - mid[-1])]))


def sweep_grid(rows, params, objective="fuel_corrected"):
    """Objective per parameter set, averaged over cycles; NaN where any cycle fails.

    Returns
    -------
    keys : list of tuple
        Parameter sets, each in ``params``' name order, axes ascending.
    values : dict of tuple -> float
        Mean objective over cycles (NaN when infeasible on any cycle).
    feasible : dict of tuple -> bool
    """
    names = list(params)
    groups: dict = {}
    for r in rows:
        groups.setdefault(tuple(r[n] for n in names), []).append(r)
    values, feasible = {}, {}
    for key, rs in groups.items():
        ok = all(r.get("feasible") for r in rs)
        feasible[key] = ok
        values[key] = float(np.mean([r[objective] for r in rs])) if ok else float("nan")
    return sorted(groups), values, feasible


def _objective_label(rows, objective):
    unit = next((r.get("unit") for r in rows if r.get("unit")), None)
    name = {"fuel_corrected": "SOC-corrected consumption",
            "consumption": "consumption"}.get(objective, objective)
    return f"{name} [{unit}]" if unit else name


def parameter_label(name):
    """``"battery.capacity_ah"`` -> ``"battery.capacity_ah [Ah]"``; no unit suffix: ``[-]``.

    Parameter names carry their unit as a suffix (battery.capacity_ah, soc_on).
    """
    units = {"_ah": "Ah", "_kg": "kg", "_w": "W", "_v": "V", "_s": "s", "_m": "m", "_m2": "m²",
             "_ohm": "Ω", "_j": "J", "_rad_s": "rad/s", "_mps": "m/s", "_pa": "Pa"}
    for suffix in sorted(units, key=len, reverse=True):
        if name.endswith(suffix):
            return f"{name} [{units[suffix]}]"
    return f"{name} [-]"


def plot_sweep(rows, params, objective="fuel_corrected", ax=None):
    """The sweep's figure: heat map (2 parameters), lines (1), or objective vs APU starts.

    * Two parameters: ``pcolormesh`` with the values at the cell centres,
      both axes ascending whatever order the range was given in, the colour
      bar in the objective's unit; a parameter set that fails on any cycle
      is hatched grey ("infeasible"), never coloured; the best feasible set
      is starred.
    * One parameter: the objective against the parameter, one line per
      cycle plus the mean, infeasible points marked with a red cross.
    * More: objective against APU starts per feasible run.

    Parameters
    ----------
    rows : list of dict
        Sweep rows (one per parameter set and cycle).
    params : dict of name -> list of values
    objective : str
        Row field plotted (``fuel_corrected`` or ``consumption``).
    ax : Axes, optional

    Returns
    -------
    Figure
    """
    names = list(params)
    label = _objective_label(rows, objective)
    if len(names) == 2:
        return _sweep_heatmap(rows, params, objective, label, ax)
    if len(names) == 1:
        return _sweep_lines(rows, names[0], objective, label, ax)
    fig, ax = _single_axes(ax, (6, 4))
    ok = [r for r in rows if r.get("feasible")]
    cycles = list(dict.fromkeys(r["cycle"] for r in rows))
    for cycle, color in zip(cycles, series_colors(len(cycles))):
        sel = [r for r in ok if r["cycle"] == cycle]
        ax.scatter([r["apu_starts"] for r in sel], [r[objective] for r in sel], s=12,
                   color=color, label=cycle)
    ax.set_xlabel("APU starts [-]")
    ax.set_ylabel(label)
    ax.set_title(f"{len(ok)} feasible of {len(rows)} runs")
    ax.legend(fontsize=8)
    return fig


def _sweep_heatmap(rows, params, objective, label, ax):
    a, b = list(params)
    xs = np.array(sorted(set(float(v) for v in params[a])))
    ys = np.array(sorted(set(float(v) for v in params[b])))
    _, values, feasible = sweep_grid(rows, params, objective)
    grid = np.full((ys.size, xs.size), np.nan)
    bad = np.zeros_like(grid, dtype=bool)
    for (va, vb), value in values.items():
        i, j = np.searchsorted(ys, vb), np.searchsorted(xs, va)
        grid[i, j] = value
        bad[i, j] = not feasible[(va, vb)]
    fig, ax = _single_axes(ax, (6.5, 4.5))
    ex, ey = _edges(xs), _edges(ys)
    mesh = ax.pcolormesh(ex, ey, np.ma.masked_invalid(grid), cmap="viridis", shading="flat")
    handles = []
    if bad.any():
        from matplotlib.patches import Patch, Rectangle
        # One hatched rectangle per infeasible cell (a QuadMesh does not draw hatches).
        for i, j in zip(*np.nonzero(bad)):
            ax.add_patch(Rectangle((ex[j], ey[i]), ex[j + 1] - ex[j], ey[i + 1] - ey[i],
                                   facecolor="0.85", edgecolor="0.55", hatch="xx", lw=0))
        handles.append(Patch(facecolor="0.85", hatch="xx", edgecolor="0.55",
                             label="infeasible on a cycle"))
    if np.isfinite(grid).any():
        i, j = np.unravel_index(np.nanargmin(grid), grid.shape)
        handles.append(ax.scatter([xs[j]], [ys[i]], marker="*", s=160, color="w",
                                  edgecolor="k", label="best (feasible on every cycle)"))
    ax.set_xlabel(parameter_label(a))
    ax.set_ylabel(parameter_label(b))
    ax.set_xlim(ex[0], ex[-1])
    ax.set_ylim(ey[0], ey[-1])
    n_cycles = len({r["cycle"] for r in rows})
    fig.colorbar(mesh, ax=ax, label=f"{label}, mean over {n_cycles} cycle(s)")
    if handles:
        ax.legend(handles=handles, fontsize=7, loc="upper right")
    return fig


def _sweep_lines(rows, name, objective, label, ax):
    fig, ax = _single_axes(ax, (6.5, 4))
    cycles = list(dict.fromkeys(r["cycle"] for r in rows))
    colors = series_colors(len(cycles) + 1)
    marked = False
    for cycle, color in zip(cycles, colors):
        sel = sorted((r for r in rows if r["cycle"] == cycle), key=lambda r: r[name])
        x = np.array([r[name] for r in sel], dtype=float)
        y = np.array([r[objective] if r.get("feasible") else np.nan for r in sel], dtype=float)
        ax.plot(x, y, "o-", ms=4, lw=1, color=color, label=cycle)
        bad = [r[name] for r in sel if not r.get("feasible")]
        if bad:
            # Crosses along the bottom edge: an infeasible run has no objective to plot.
            ax.plot(bad, np.full(len(bad), 0.03), "x", color=INFEASIBLE_COLOR, ms=7,
                    transform=ax.get_xaxis_transform(), clip_on=False,
                    label="infeasible (on the axis)" if not marked else None)
            marked = True
    if len(cycles) > 1:
        keys, values, _ = sweep_grid(rows, {name: None}, objective)
        ax.plot([k[0] for k in keys], [values[k] for k in keys], "ks--", ms=4, lw=1.4,
                label="mean over cycles (feasible on all)")
    ax.set_xlabel(parameter_label(name))
    ax.set_ylabel(label)
    ax.legend(fontsize=8)
    return fig
