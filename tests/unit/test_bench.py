"""The strategy benchmark on a small matrix."""

import pytest

from cli_json import cli_results
from ems.cli import main


def test_bench_table_files_and_gaps(tmp_path, capsys):
    out = tmp_path / "bench"
    assert main(["bench", "--vehicles", "series_phev", "--cycles", "ECE15,EUDC",
                 "--strategies", "thermostatic,ecms", "--nx", "801", "--nu", "61",
                 "--out", str(out), "--json"]) == 0
    rows = cli_results(capsys.readouterr().out)
    assert {(r["cycle"], r["strategy"]) for r in rows} >= {
        ("ECE15", "thermostatic"), ("ECE15", "ecms"), ("EUDC", "dp_bound")}
    for name in ("results.csv", "results.json", "results.md", "gap_to_dp.png"):
        assert (out / name).stat().st_size > 100
    _check_tidy(rows, out)
    for r in rows:
        if r.get("gap_percent") is not None:
            # Equal final SOC: no strategy beats the DP by more than its discretisation
            # error at 801 x 61 (0.1 % SOC grid, docs/validation.md: grid convergence,
            # plus its 61 APU levels against the strategy's own; see
            # test_properties_dp.py): -0.5 %.
            assert r["gap_percent"] > -0.5
    assert main(["bench", "--vehicles", "microcab_h2ev", "--cycles", "US06", "--strategies",
                 "ecms", "--out", str(out), "--json"]) == 0
    rows = cli_results(capsys.readouterr().out)
    assert rows[0]["status"].startswith("infeasible") and "motor speed" in rows[0]["status"]
    # A fuel-cell hybrid with a Thevenin battery gets the two-state DP row.
    assert main(["bench", "--vehicles", "microcab_h2ev", "--cycles", "ECE15", "--strategies",
                 "load_follower", "--out", str(out), "--json"]) == 0
    rows = {r["strategy"]: r for r in cli_results(capsys.readouterr().out)}
    rows["DP"] = rows["dp_bound"]
    assert rows["DP"]["status"] == "ok" and "RC voltage" in rows["DP"]["label"]
    # The rule ends below the initial SOC: compare with its SOC-corrected figure,
    # and at its own final SOC (a short cycle: re-solved per strategy).
    assert rows["DP"]["h2_g_per_km"] < rows["load_follower"]["h2_corrected_g_per_km"]
    # JSON and CSV name each consumption figure with its unit, never a bare number.
    assert "consumption" not in rows["DP"] and "unit" not in rows["DP"]
    header = (out / "results.csv").read_text().splitlines()[0].split(",")
    assert "fuel_l_per_100km" in header and "h2_g_per_km" in header and "unit" not in header
    assert rows["load_follower"]["gap_percent"] > 0.0


def test_bench_rejects_unknown_strategy(tmp_path, capsys):
    assert main(["bench", "--strategies", "ecmss", "--out", str(tmp_path)]) == 2
    assert "unknown strategies ecmss" in capsys.readouterr().err


def test_every_default_two_state_cycle_gets_per_strategy_gaps():
    """The size rule covers the default matrix: han_agv on AGV gets gaps at equal final SOC."""
    from ems import cycles
    from ems.bench import DEFAULT_MATRIX, TWO_STATE_GAP_MAX_STEPS
    from ems.presets import load_vehicle
    two_state = [(v, c) for v, cs in DEFAULT_MATRIX.items() for c in cs
                 if load_vehicle(v).battery.level == "thevenin" and load_vehicle(v).has_apu]
    assert ("han_agv", "AGV") in two_state
    for _, c in two_state:
        assert cycles.load(c).time_s.size - 1 <= TWO_STATE_GAP_MAX_STEPS


def test_cycles_beyond_the_size_rule_get_the_charge_sustaining_row_only(monkeypatch):
    import ems.bench
    monkeypatch.setattr(ems.bench, "TWO_STATE_GAP_MAX_STEPS", 100)
    rows = {r["strategy"]: r
            for r in ems.bench.run_pair("microcab_h2ev", "ECE15", ("load_follower",))}
    rows["DP"] = rows["dp_bound"]
    assert rows["load_follower"].get("gap_percent") is None
    assert "no gap" in rows["load_follower"]["status"] and "100 steps" in \
        rows["load_follower"]["status"]
    assert rows["DP"]["status"] == "ok"


def test_workers_start_after_a_parallel_kernel_ran_in_this_process():
    """GNU OpenMP aborts a child forked after its threads started.

    A session that solved a DP (numba's parallel kernel: OpenMP threads)
    and then runs the benchmark with workers must still get its rows: the
    pool then spawns its workers (ems.workers.pool_context).
    """
    from ems.bench import run_benchmark
    from ems.dp import solve
    from ems.workers import pool_context

    solve("series_phev", "ECE15", nx=101, nu=11)
    assert pool_context().get_start_method() == "spawn"
    rows = run_benchmark({"series_phev": ("ECE15",)}, ("thermostatic",), jobs=2, nx=101, nu=11,
                         progress=False)
    assert [r["strategy"] for r in rows][:2] == ["thermostatic", "dp_bound"]
    assert rows[1]["label"] == "DP bound (101x11)" and rows[1]["dp_grid"] == "101x11"
    assert all(r["status"].startswith("ok") for r in rows[:2])


def test_workers_with_a_hybrid_in_the_matrix_warm_up_in_two_processes():
    """A matrix with a P2 compiles its loops beside the DP kernels (two warm-up workers,
    ems.bench._compile_loops) and then runs every pair in the pool: rows of both
    kinds, each pair with its DP bound."""
    from ems.bench import run_benchmark
    rows = run_benchmark({"series_phev": ("ECE15",), "parallel_p2": ("ECE15",)}, ("ecms",),
                         jobs=2, nx=101, nu=11, progress=False)
    by_vehicle = {}
    for r in rows:
        by_vehicle.setdefault(r["vehicle"], []).append(r["strategy"])
    assert set(by_vehicle) == {"series_phev", "parallel_p2"}
    assert all("dp_bound" in strategies for strategies in by_vehicle.values())
    assert all(r["status"].startswith("ok") for r in rows if r["strategy"] == "dp_bound")


def test_one_dp_solve_per_final_soc_within_a_pair(monkeypatch):
    """Two strategies that end at the same SOC share one DP solve (and a strategy ending at
    another SOC and the charge-sustaining row get their own): three solves, not four."""
    import ems.bench
    import ems.dp
    calls = []
    real = ems.dp.solve
    monkeypatch.setattr(ems.dp, "solve",
                        lambda *a, **kw: (calls.append((kw["final_soc"],
                                                        kw["final_tolerance"])),
                                          real(*a, **kw))[1])
    rows = ems.bench.run_pair("series_phev", "NEDC", ("thermostatic", "thermostatic",
                                                       "soc_band"), nx=101, nu=11)
    gaps = [r for r in rows if r["strategy"] in ("thermostatic", "soc_band")]
    assert len(gaps) == 3 and all(r.get("gap_percent") is not None for r in gaps)
    assert gaps[0]["dp_at_final_soc"] == gaps[1]["dp_at_final_soc"]
    assert len(calls) == len(set(calls)) == 3


def _check_tidy(rows, out):
    """Tidy rows (issue 16): registry names in `strategy`, settings in their own columns,
    missing numbers null (never "-"), a Markdown pipe table, Parquet with numeric types."""
    from ems.bench import CONVEX_BOUND, DP_BOUND
    from ems.strategies import REGISTRY
    assert {r["strategy"] for r in rows} <= set(REGISTRY) | {DP_BOUND, CONVEX_BOUND}
    ecms = next(r for r in rows if r["strategy"] == "ecms")
    assert ecms["label"] == f"ecms (s={ecms['equivalence_factor']:.3f})"
    assert ecms["penalty_gain"] == 0.0
    convex = next(r for r in rows if r["strategy"] == CONVEX_BOUND)
    assert convex["apu_starts"] is None
    assert all(isinstance(r.get("apu_starts"), (int, type(None))) for r in rows)
    md = (out / "results.md").read_text().splitlines()
    table = [line for line in md if line.startswith("|")]
    assert table[0].startswith("| vehicle | cycle | strategy |") and table[1].startswith("|---")
    assert len(table) == len(rows) + 2 and "```" not in "\n".join(md)
    pq = pytest.importorskip("pyarrow.parquet")
    back = pq.read_table(out / "results.parquet")
    assert str(back.schema.field("apu_starts").type) == "int64"
    assert back.column("strategy").to_pylist() == [r["strategy"] for r in rows]
    import csv
    with (out / "results.csv").open() as fh:
        assert all(r["apu_starts"] != "-" for r in csv.DictReader(fh))
