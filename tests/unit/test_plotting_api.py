"""Plotting API: Figures without pyplot, no backend change, saving, and what each plot shows."""

import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from matplotlib.figure import Figure

from ems import plotting
from ems.errors import EmsInputError
from ems.simulate import simulate

PACKAGE = Path(plotting.__file__).parent


@pytest.fixture(scope="module")
def phev():
    return simulate("series_phev", "ECE15", "thermostatic")


@pytest.fixture(scope="module")
def fuel_cell():
    return simulate("microcab_h2ev", "UDC", "fixed_power")


def _labels(fig):
    return [a.get_xlabel() for a in fig.axes] + [a.get_ylabel() for a in fig.axes]


def _units_everywhere(fig):
    """Every non-empty axis label names a unit in brackets."""
    labels = [t for t in _labels(fig) if t]
    assert labels and all(re.search(r"\[[^\]]+\]", t) for t in labels), labels


def test_the_library_never_sets_the_backend_nor_imports_pyplot():
    for path in PACKAGE.rglob("*.py"):
        text = path.read_text()
        assert "matplotlib.use(" not in text, path
        assert "import matplotlib.pyplot" not in text and "_pyplot" not in text, path


def test_plots_leave_pyplot_and_the_backend_alone(tmp_path):
    code = (
        "import sys, matplotlib\n"
        "from ems import cycles, plotting\n"
        "fig = plotting.plot_cycle(cycles.load('NEDC'))\n"
        "plotting.save_figure(fig, sys.argv[1])\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
        "assert matplotlib.rcParams['backend'] == 'svg', matplotlib.rcParams['backend']\n")
    env = {"MPLBACKEND": "svg", "NUMBA_NUM_THREADS": "1", "PATH": ""}
    import os
    env = {**os.environ, **env}
    done = subprocess.run([sys.executable, "-c", code, str(tmp_path / "c.png")], env=env,
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]


def test_plot_cycle_returns_a_figure_or_draws_into_given_axes():
    from ems import cycles
    fig = plotting.plot_cycle(cycles.load("FTP75"))
    assert isinstance(fig, Figure) and len(fig.axes) == 1
    _units_everywhere(fig)
    mine, axes = plotting.new_figure(nrows=1, ncols=2)
    out = plotting.plot_cycle(cycles.load("NEDC"), ax=axes[0, 1])
    assert out is mine and len(axes[0, 0].lines) == 0
    assert [l.get_label() for l in axes[0, 1].lines].count("speed") == 1


def test_plot_result_names_the_apu_and_marks_infeasible_steps(phev, fuel_cell):
    fig = plotting.plot_result(fuel_cell)
    _units_everywhere(fig)
    assert fig.axes[3].get_ylabel() == "fuel cell on [-]"
    assert "fuel cell to bus" in [l.get_label() for l in fig.axes[2].lines]
    assert plotting.plot_result(phev).axes[3].get_ylabel() == "genset on [-]"
    bad = simulate("han_agv", "NEDC", "fixed_power")
    assert not bad.feasible
    fig = plotting.plot_result(bad)
    spans = [p for p in fig.axes[1].patches if p.get_label() == "infeasible step"]
    assert spans, "infeasible steps must be shaded"


def test_dp_comparison_names_the_optimum(phev):
    fig = plotting.plot_dp_comparison(phev, phev, optimal_label="DP at equal final SOC")
    labels = [l.get_label() for l in fig.axes[0].lines]
    assert labels == ["DP at equal final SOC", "thermostatic"]
    assert fig.axes[1].get_ylabel() == "genset power [kW]"
    _units_everywhere(fig)


@pytest.mark.parametrize("suffix", [".png", ".svg", ".pdf", ".jpg"])
def test_save_figure_writes_any_matplotlib_format(tmp_path, phev, suffix):
    path = plotting.save_figure(plotting.plot_result(phev), tmp_path / f"r{suffix}")
    assert path.stat().st_size > 1000


def test_save_figure_default_resolution_is_150_dpi(tmp_path):
    fig, _ = plotting.new_figure((4, 2))
    path = plotting.save_figure(fig, tmp_path / "f.png", bbox_inches=None)
    width = int.from_bytes(path.read_bytes()[16:20], "big")
    assert width == 4 * plotting.DEFAULT_DPI == 600


def test_save_figure_refuses_an_unknown_format(tmp_path):
    fig, _ = plotting.new_figure()
    with pytest.raises(EmsInputError, match="formats are"):
        plotting.save_figure(fig, tmp_path / "f.docx")


@pytest.mark.parametrize("n", [3, 11, 20, 35, 70])
def test_series_colors_are_distinct(n):
    colors = plotting.series_colors(n)
    assert len(colors) == n and len({tuple(np.round(c[:3], 6)) for c in colors}) == n


def _bench_rows():
    names = ["thermostatic", "soc_band", "power_follower", "ecms", "aecms", "fixed_power",
             "microcab", "load_follower", "mpc", "mpc_causal", "mpc_qp"]
    gaps = [158.0, 0.1, 21.5, 0.2, 1.4, 3.0, 5.0, 0.5, 0.3, 1.7, 0.8]
    rows = [{"vehicle": "series_phev", "cycle": "NEDC", "strategy": n, "gap_percent": g}
            for n, g in zip(names, gaps)]
    rows.append({"vehicle": "series_phev", "cycle": "NEDC", "strategy": "DP bound (1001x101)",
                 "gap_percent": 0.0})
    rows.append({"vehicle": "series_phev", "cycle": "NEDC", "strategy": "infeasible_one",
                 "gap_percent": None})
    return names, gaps, rows


def test_gap_plot_shows_small_gaps_with_labels_colours_and_table_order():
    names, gaps, rows = _bench_rows()
    fig = plotting.plot_gap_to_dp(rows)
    ax = fig.axes[0]
    assert ax.get_xscale() == "symlog"
    assert "[%]" in ax.get_xlabel()
    bars = ax.patches
    assert len(bars) == len(names)  # neither the DP row nor the row without a gap
    # Sorted by gap (top to bottom), one distinct colour per strategy.
    widths = [b.get_width() for b in sorted(bars, key=lambda b: b.get_y())]
    assert widths == sorted(gaps)
    assert len({b.get_facecolor() for b in bars}) == len(names)
    # Every bar carries its value; the legend follows the table's order.
    texts = [t.get_text() for t in ax.texts]
    assert "+0.10 %" in texts and "+158.00 %" in texts
    assert [t.get_text() for t in ax.get_legend().get_texts()] == names


def _sweep_rows(a_values, b_values, bad=(0.4, 0.5)):
    rows = []
    for cycle in ("NEDC", "HWFET"):
        for a in a_values:
            for b in b_values:
                ok = not ((a, b) == bad and cycle == "HWFET")
                rows.append({"soc_on": a, "soc_off": b, "cycle": cycle, "unit": "L/100km",
                             "fuel_corrected": 4.0 - 0.1 * a + b + (0.01 if cycle == "NEDC" else 0),
                             "consumption": 4.0, "apu_starts": 3, "feasible": ok})
    return rows


def test_heatmap_marks_sets_infeasible_on_any_cycle_and_keeps_axes_ascending():
    a_values, b_values = [0.42, 0.4, 0.38], [0.6, 0.5]   # reversed ranges
    rows = _sweep_rows(a_values, b_values, bad=(0.4, 0.5))
    params = {"soc_on": a_values, "soc_off": b_values}
    fig = plotting.plot_sweep(rows, params)
    ax = fig.axes[0]
    mesh = ax.collections[0]
    values = mesh.get_array().reshape(2, 3)
    # Rows: soc_off ascending (0.5, 0.6); columns: soc_on ascending (0.38, 0.40, 0.42).
    assert np.ma.is_masked(values[0, 1])              # (0.40, 0.50) fails on HWFET
    assert values[0, 2] == pytest.approx(4.0 - 0.042 + 0.5 + 0.005)   # mean over cycles
    x0, x1 = ax.get_xlim()
    y0, y1 = ax.get_ylim()
    assert x0 < x1 and y0 < y1
    # Cell centres at the parameter values: edges halfway between them.
    assert (x0, x1) == pytest.approx((0.37, 0.43)) and (y0, y1) == pytest.approx((0.45, 0.65))
    # The best cell is feasible on every cycle and starred.
    star = [c for c in ax.collections if c.get_label().startswith("best")][0]
    assert tuple(star.get_offsets()[0]) != pytest.approx((0.40, 0.50))
    assert "[L/100km]" in fig.axes[1].get_ylabel()   # the colour bar has the unit
    assert ax.get_xlabel() == "soc_on [-]"


def test_one_parameter_sweep_draws_objective_against_the_parameter_per_cycle():
    a_values = [0.44, 0.40, 0.36]
    rows = [r for r in _sweep_rows(a_values, [0.5], bad=(0.40, 0.5))]
    for r in rows:
        r.pop("soc_off")
    fig = plotting.plot_sweep(rows, {"soc_on": a_values})
    ax = fig.axes[0]
    labels = [l.get_label() for l in ax.lines]
    assert labels[:2] == ["NEDC", "HWFET"] and "mean over cycles (feasible on all)" in labels
    nedc = ax.lines[0]
    assert list(nedc.get_xdata()) == sorted(a_values)
    hwfet = ax.lines[1].get_ydata()
    assert np.isnan(hwfet[1]) and np.isfinite(hwfet[[0, 2]]).all()
    assert "infeasible (on the axis)" in labels
    _units_everywhere(fig)


def test_dp_plot_compares_with_the_dp_at_the_strategys_final_soc(tmp_path, monkeypatch):
    from ems.cli import main
    saved = {}

    def capture(fig, path, dpi=plotting.DEFAULT_DPI, **kw):
        saved["fig"], saved["path"] = fig, Path(path)
        return Path(path)

    monkeypatch.setattr(plotting, "save_figure", capture)
    assert main(["dp", "--vehicle", "series_phev", "--cycle", "ECE15", "--nx", "201", "--nu",
                 "21", "--compare", "thermostatic", "--plot", str(tmp_path / "dp.svg"),
                 "--json"]) == 0
    ax = saved["fig"].axes[0]
    assert [l.get_label() for l in ax.lines] == ["DP at equal final SOC", "thermostatic"]
    dp_soc, run_soc = (l.get_ydata()[-1] for l in ax.lines)
    assert dp_soc == pytest.approx(run_soc, abs=2e-3)   # equal final SOC
