#!/usr/bin/env python3
"""Targeted mutation check: plant small bugs in a copy of ems, run the related tests.

Each mutation is a source text replacement (it must match exactly once). For
each one the repository (without .git, .venv and notebooks) is copied to a
temporary directory with modification times preserved, so numba's on-disk
cache of unchanged modules stays valid; ems's own cache stamp
(``ems/_jit_cache.py``) clears the cache of the kernel modules that depend on
a mutated module, and those kernels then compile cold. The mutation is applied there
and only its related test files run, with ``NUMBA_NUM_THREADS=1`` and the copy
first on ``PYTHONPATH``. A mutation is *caught* when pytest reports failures
(exit status 1); any other status is reported as it is.

On demand, not in CI (cold compiles make it take 30-90 min on 2 cores):

    python scripts/mutation_check.py                 # all mutations
    python scripts/mutation_check.py --only M03,M17  # some
    python scripts/mutation_check.py --list          # the table, no runs
    python scripts/mutation_check.py --markdown out.md

The result table is recorded in docs/testing.md.
"""

from __future__ import annotations

import argparse
import os
import shutil
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
LOG_DIR: Path | None = None


@dataclass(frozen=True)
class Mutation:
    key: str
    area: str
    path: str
    old: str
    new: str
    tests: tuple
    what: str


U = "tests/unit/"
V = "tests/validation/"
MUTATIONS = [
    # --- the audit's three survivors (issue 20)
    Mutation("M01", "strategies", "ems/tuning.py",
             'return {"equivalence_factor": best[1],',
             'return {"equivalence_factor": 1.15 * best[1],',
             (U + "test_strategies.py",), "ECMS tuning returns 1.15x the tuned factor"),
    Mutation("M02", "diagnosis", "ems/diagnosis/fitting.py", "MIN_HELD_OUT_GAIN = 0.20",
             "MIN_HELD_OUT_GAIN = 0.05", (U + "test_diagnosis.py",),
             "significance threshold 20 % -> 5 %"),
    Mutation("M03", "readers", "ems/cycles/io.py",
             "    if np.any(v < 0):\n        k = int(np.flatnonzero(v < 0)[0])",
             "    if False:\n        k = int(np.flatnonzero(v < 0)[0])",
             (U + "test_cycle_io.py",), ".mat reader's speed check removed"),
    # --- components
    Mutation("M04", "components", "ems/components/battery.py",
             "interp1_clamped(soc, soc_grid, r_dis) if power_w >= 0.0 else \\\n"
             "        interp1_clamped(soc, soc_grid, r_chg)",
             "interp1_clamped(soc, soc_grid, r_dis) if power_w >= 0.0 else \\\n"
             "        interp1_clamped(soc, soc_grid, r_dis)",
             (U + "test_properties_energy.py",), "battery charges through the discharge resistance"),
    Mutation("M05", "components", "ems/components/battery.py",
             "soc_next = soc - current * dt_s / s[s0 + BATTERY_CAPACITY_C]",
             "soc_next = soc - current * dt_s / (1.01 * s[s0 + BATTERY_CAPACITY_C])",
             (U + "test_properties_energy.py",), "capacity 1 % larger in the SOC update"),
    Mutation("M06", "components", "ems/components/battery.py",
             "v_next = v_rc * decay + r1 * current * (1.0 - decay)",
             "v_next = v_rc * decay + 0.9 * r1 * current * (1.0 - decay)",
             (U + "test_battery.py",), "RC branch charges 10 % slower"),
    Mutation("M07", "components", "ems/components/fuel_cell.py",
             "/ (2 * FARADAY_C_PER_MOL))", "/ (2.1 * FARADAY_C_PER_MOL))",
             (U + "test_fuel_cell.py",), "hydrogen rate 5 % low (Faraday)"),
    Mutation("M08", "components", "ems/components/road_load.py",
             "s[BODY_AERO] = 0.5 * body.air_density_kg_m3",
             "s[BODY_AERO] = 0.45 * body.air_density_kg_m3",
             (U + "test_road_load.py",), "aerodynamic drag 10 % low"),
    Mutation("M09", "components", "ems/components/transmission.py",
             "return (efficiency * out_torque_nm + p0_over_w) / ratio",
             "return (out_torque_nm + p0_over_w) / ratio",
             (U + "test_transmission.py",), "no transmission loss when braking"),
    Mutation("M10", "components", "ems/components/electric_machine.py",
             "else speed_rad_s * torque_nm * value",
             "else speed_rad_s * torque_nm / value",
             (U + "test_electric_machine.py",), "efficiency map applied upside down"),
    # --- plant
    Mutation("M11", "plant", "ems/powertrains/plant.py", "bus_in = dc[DC_EFFICIENCY] * p_apu",
             "bus_in = p_apu", (U + "test_properties_energy.py",),
             "DC/DC converter without loss"),
    Mutation("M12", "plant", "ems/powertrains/plant.py", "fuel_kg_s = fuel_w / dc[DC_FUEL_LHV]",
             "fuel_kg_s = fuel_w / (1.02 * dc[DC_FUEL_LHV])", (U + "test_properties_energy.py",),
             "genset fuel mass from a 2 % higher LHV"),
    Mutation("M13", "plant", "ems/components/engine.py",
             "engine_torque = traction_input_torque_nm(gen_torque, speed, ratio, eff, p0, wmin)",
             "engine_torque = traction_input_torque_nm(gen_torque, speed, ratio, 1.0, p0, wmin)",
             (U + "test_properties_energy.py",), "genset coupling loss dropped"),
    # --- DP
    Mutation("M14", "dp", "ems/dp/kernels.py",
             "lo_v[k] = v_lo[0] if lo_clamped[k] else lo_step[k] + lo_v[k + 1]",
             "lo_v[k] = lo_step[k] + lo_v[k + 1]",
             (U + "test_properties_dp.py",), "lower boundary line ignores its clamp"),
    Mutation("M15", "dp", "ems/dp/kernels.py",
             "hi_v[k] = v_hi[v_hi.size - 1] if hi_clamped[k] else hi_step[k] + hi_v[k + 1]",
             "hi_v[k] = hi_step[k] + hi_v[k + 1]",
             (U + "test_properties_dp.py",
              U + "test_dp.py::test_backward_value_near_the_top_of_the_window"),
             "upper boundary line ignores its clamp"),
    Mutation("M16", "dp", "ems/dp/solver.py", "FINAL_TOLERANCE = 2e-4",
             "FINAL_TOLERANCE = 2e-3", (U + "test_properties_dp.py",),
             "charge-sustaining window 10x wider"),
    Mutation("M17", "dp", "ems/dp/problem.py",
             "battery_power = d.bus_power_w[:, None] - bus_in[None, :]",
             "battery_power = d.bus_power_w[:, None] - 0.99 * bus_in[None, :]",
             (U + "test_properties_dp.py",), "DP stage costs with 1 % of the APU lost"),
    Mutation("M18", "dp", "ems/dp/kernels.py",
             "        xq = min(max(x - current * dt_c, lo_x), hi_x)\n        f = (xq",
             "        xq = min(max(x - 1.001 * current * dt_c, lo_x), hi_x)\n        f = (xq",
             (U + "test_properties_dp.py",), "kernel's SOC step 0.1 % long"),
    # --- strategies
    Mutation("M19", "strategies", "ems/strategies/ecms.py",
             "cost = sig[S_PFUEL] + s_eff * sig[S_OCV] * sig[S_IBATT]",
             "cost = sig[S_PFUEL] + s_eff * sig[S_OCV] * abs(sig[S_IBATT])",
             (U + "test_strategies.py",), "ECMS charges charging as if it were discharging"),
    Mutation("M20", "strategies", "ems/strategies/rules.py",
             "    if soc < params[SB_SOC_ON]:", "    if soc < params[SB_SOC_OFF]:",
             (U + "test_strategies.py",), "SOC-band rule without hysteresis"),
    Mutation("M21", "strategies", "ems/strategies/thermostatic.py",
             "ramp_rad_s_per_s=5.0", "ramp_rad_s_per_s=6.0",
             (U + "test_simulate.py",), "latch ramp 6 rad/s per second instead of 5"),
    # --- MPC
    Mutation("M22", "mpc", "ems/strategies/mpc.py",
             "cost += p[_S] * p[_QC] * p[_OCV] * (e + e * e / (2 * p[_WIDTH]))",
             "cost += p[_S] * p[_QC] * p[_OCV] * (e * e / (2 * p[_WIDTH]))",
             (U + "test_mpc.py",), "MPC terminal cost loses its linear term"),
    Mutation("M23", "mpc", "ems/strategies/mpc_qp.py",
             "q[k] -= (s + w * x_off) * g[k]", "q[k] -= (s - w * x_off) * g[k]",
             (U + "test_mpc_qp.py",), "QP MPC's SOC-error weight with the wrong sign"),
    # --- convex
    Mutation("M24", "convex", "ems/convex/program.py",
             "a_c = b.loss_charge_per_w / _KW", "a_c = b.loss_discharge_per_w / _KW",
             (U + "test_convex.py",), "convex program charges with the discharge loss"),
    # --- diagnosis
    Mutation("M25", "diagnosis", "ems/diagnosis/fitting.py", "MIN_DELTA_BIC = 10.0",
             "MIN_DELTA_BIC = 2.0", (U + "test_diagnosis.py",), "BIC threshold 10 -> 2"),
    Mutation("M26", "diagnosis", "ems/diagnosis/measured.py",
             "spike = dev > 10 * max(scale", "spike = dev > 1000 * max(scale",
             (U + "test_measured.py",), "spike detector blind"),
    # --- readers
    Mutation("M27", "readers", "ems/presets.py",
             "raise EmsInputError(f\"unknown key '{key}'{tip}\", source=source, parameter=key)",
             "pass", (U + "test_presets.py",), "TOML unknown keys accepted"),
    Mutation("M28", "readers", "ems/cycles/io.py",
             "    check_speed_units(t, v, declared=\"speed_mps\" if speed_unit == \"mps\"",
             "    0 and check_speed_units(t, v, declared=\"speed_mps\" if speed_unit == \"mps\"",
             (U + "test_cycle_io.py",), ".mat reader's unit check removed"),
    # --- forward decomposition
    Mutation("M29", "forward", "ems/forward/compare.py",
             "alone = replace(off, **{switch: getattr(dynamics, switch)})",
             "alone = dynamics",
             (U + "test_forward.py",), "a share from the full run instead of the dynamic alone"),
]


def copy_tree(dest: Path) -> None:
    skip = {".git", ".venv", "notebooks", ".hypothesis", ".pytest_cache"}
    for item in ROOT.iterdir():
        if item.name in skip:
            continue
        target = dest / item.name
        if item.is_dir():
            shutil.copytree(item, target, copy_function=shutil.copy2, symlinks=True)
        else:
            shutil.copy2(item, target)
    # The editable install maps ems._cycle_data to cycles/; the copy must carry it.
    shutil.copytree(ROOT / "cycles", dest / "ems" / "_cycle_data", copy_function=shutil.copy2)


def check_mutations(mutations) -> None:
    for m in mutations:
        text = (ROOT / m.path).read_text()
        n = text.count(m.old)
        if n != 1:
            raise SystemExit(f"{m.key}: the text to mutate occurs {n} times in {m.path}")
        for t in m.tests:
            if not (ROOT / t.split("::")[0]).is_file():
                raise SystemExit(f"{m.key}: no test file {t}")


def run_one(m: Mutation, timeout_s: float) -> dict:
    with tempfile.TemporaryDirectory(prefix=f"ems-{m.key}-") as tmp:
        tmp = Path(tmp)
        copy_tree(tmp)
        target = tmp / m.path
        text = target.read_text()
        target.write_text(text.replace(m.old, m.new, 1))
        env = dict(os.environ, NUMBA_NUM_THREADS="1", PYTHONPATH=str(tmp),
                   MPLBACKEND="Agg")
        probe = subprocess.run([sys.executable, "-c", "import ems; print(ems.__file__)"],
                               cwd=tmp, env=env, capture_output=True, text=True)
        if not probe.stdout.strip().startswith(str(tmp)):
            raise SystemExit(f"{m.key}: the copy is not what gets imported ({probe.stdout!r} "
                             f"{probe.stderr[-500:]!r})")
        cmd = [sys.executable, "-m", "pytest", "-q", "-x", "-p", "no:cacheprovider",
               "-o", "addopts=", "--no-header", *m.tests]
        t0 = time.perf_counter()
        try:
            proc = subprocess.run(cmd, cwd=tmp, env=env, capture_output=True, text=True,
                                  timeout=timeout_s)
            code, out = proc.returncode, proc.stdout
        except subprocess.TimeoutExpired as exc:
            code, out = "timeout", (exc.stdout or b"").decode() if isinstance(
                exc.stdout, bytes) else (exc.stdout or "")
        wall = time.perf_counter() - t0
    if LOG_DIR is not None:
        (LOG_DIR / f"{m.key}.log").write_text(out)
    status = {0: "SURVIVED", 1: "caught"}.get(code, f"status {code}")
    # A mutant that does not compile or import is no test of the tests.
    if any(f"{kind}:" in out for kind in ("NameError", "SyntaxError", "TypingError",
                                          "ImportError", "IndentationError")):
        status = "invalid mutant"
    failed = [line.split(" ")[1] for line in out.splitlines() if line.startswith("FAILED ")]
    return {"key": m.key, "area": m.area, "what": m.what, "file": m.path,
            "tests": ", ".join(Path(t).name.replace("::", " :: ") for t in m.tests), "status": status,
            "failed": failed[:1], "wall_s": wall}


def markdown(rows) -> str:
    lines = ["| # | area | mutation | file | tests run | result | first failing test | s |",
             "|---|---|---|---|---|---|---|---|"]
    for r in rows:
        first = r["failed"][0].split("::", 1)[-1] if r["failed"] else ""
        lines.append(f"| {r['key']} | {r['area']} | {r['what']} | `{r['file']}` | {r['tests']} "
                     f"| {r['status']} | {first} | {r['wall_s']:.0f} |")
    caught = sum(r["status"] == "caught" for r in rows)
    lines.append("")
    lines.append(f"{caught} of {len(rows)} mutations caught.")
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--only", help="comma-separated mutation keys")
    ap.add_argument("--list", action="store_true", help="list the mutations and exit")
    ap.add_argument("--timeout", type=float, default=1800.0, help="per mutation [s]")
    ap.add_argument("--markdown", help="also write the result table to this file")
    ap.add_argument("--logs", help="folder for each mutation's pytest output")
    args = ap.parse_args(argv)
    global LOG_DIR
    if args.logs:
        LOG_DIR = Path(args.logs)
        LOG_DIR.mkdir(parents=True, exist_ok=True)
    chosen = MUTATIONS
    if args.only:
        keys = set(args.only.split(","))
        chosen = [m for m in MUTATIONS if m.key in keys]
    check_mutations(chosen)
    if args.list:
        for m in chosen:
            print(f"{m.key}  {m.area:11s} {m.what}  [{m.path}; {', '.join(m.tests)}]")
        return 0
    rows = []
    for m in chosen:
        row = run_one(m, args.timeout)
        rows.append(row)
        print(f"{row['key']} {row['status']:9s} {row['wall_s']:6.0f} s  {row['what']}"
              + (f"  <- {row['failed'][0]}" if row["failed"] else ""), flush=True)
    table = markdown(rows)
    print()
    print(table)
    if args.markdown:
        Path(args.markdown).write_text(table + "\n")
    return 0 if all(r["status"] == "caught" for r in rows) else 1


if __name__ == "__main__":
    sys.exit(main())
