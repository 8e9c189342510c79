"""A FASTSim 3 BEV translated into ems: energy per km on UDDS and HWFET against FASTSim.

Usage: ``python benchmarks/bench_fastsim.py [--vehicle FILE.yaml|.json]``

With ``fastsim`` installed (``pip install fastsim``; not an ems dependency) the
script takes FASTSim 3's Renault Zoe and its UDDS and HWFET cycles from FASTSim's
own resources, writes them to files, reads them with :mod:`ems.interop.fastsim`,
runs both tools and compares energy per km at the battery terminal (the
electrical energy out of the battery, which does not depend on the battery's
loss model: FASTSim's constant efficiency and ems' resistance differ there by
construction). Without fastsim, give ``--vehicle`` a FASTSim 3 BEV file; the
script runs ems alone on the bundled UDDS and HWFET and says why FASTSim's
figures are missing.

Printed: per cycle, FASTSim's and ems' Wh/km at the battery terminal and at the
wheels (traction energy), and their differences.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

import numpy as np

from ems import cycles
from ems.interop import fastsim as interop
from ems.simulate import simulate

CYCLES = ("udds", "hwfet")


def ems_energy(vehicle, cycle) -> dict:
    """Battery-terminal and wheel-traction energy per km [Wh/km] of an ems run."""
    r = simulate(vehicle, cycle, "battery_only")
    s = r.signals
    dt = np.diff(r.time_s)
    km = r.kpis["distance_km"]
    terminal = float(np.sum(s["battery_voltage_v"] * s["battery_current_a"] * dt))
    traction = float(np.sum(np.maximum(s["wheel_power_w"], 0.0) * dt))
    return {"terminal_wh_per_km": terminal / 3600 / km, "traction_wh_per_km": traction / 3600 / km,
            "km": km, "feasible": r.feasible}


def fastsim_energy(fsim, veh, cyc) -> dict:
    """The same figures from a FASTSim 3 run."""
    sd = fsim.SimDrive(veh, cyc)
    sd.run() if hasattr(sd, "run") else sd.walk()
    df = sd.to_dataframe()
    km = float(df["veh.history.dist_meters"].iloc[-1]) / 1000
    terminal = float(df["veh.pt_type.BEV.res.history.energy_out_electrical_joules"].iloc[-1])
    traction = float(np.sum(np.maximum(df["veh.history.pwr_tractive_watts"].to_numpy(), 0.0)
                            * np.diff(df["cyc.time_seconds"].to_numpy(), prepend=0.0)))
    return {"terminal_wh_per_km": terminal / 3600 / km, "traction_wh_per_km": traction / 3600 / km,
            "km": km}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--vehicle", help="a FASTSim 3 BEV file (default: FASTSim's Renault Zoe, "
                                          "needs fastsim installed)")
    args = parser.parse_args(argv)
    try:
        import fastsim as fsim
    except ImportError:
        fsim = None
    work = Path(tempfile.mkdtemp(prefix="bench_fastsim_"))
    if fsim is None:
        print("fastsim is not installed (pip install fastsim): FASTSim's own figures are "
              "skipped, ems runs the translated vehicle alone.", file=sys.stderr)
        if not args.vehicle:
            print("give --vehicle FILE (a FASTSim 3 BEV YAML/JSON) to run without fastsim",
                  file=sys.stderr)
            return 2
        veh_path = Path(args.vehicle)
        cycle_files = {}
    else:
        veh_fs = (fsim.Vehicle.from_file(args.vehicle) if args.vehicle else
                  fsim.Vehicle.from_resource("2022_Renault_Zoe_ZE50_R135.yaml"))
        veh_path = work / "vehicle.yaml"
        veh_fs.to_file(str(veh_path))
        cycle_files = {}
        for name in CYCLES:
            path = work / f"{name}.csv"
            fsim.Cycle.from_resource(f"{name}.csv").to_file(str(path))
            cycle_files[name] = path
    imported = interop.read_vehicle(veh_path)
    if imported.vehicle is None:
        print(imported.report, file=sys.stderr)
        return 2
    print(imported.report, file=sys.stderr)
    rows = []
    for name in CYCLES:
        if name in cycle_files:
            cyc = interop.read_cycle(cycle_files[name])
        else:
            cyc = cycles.load(name.upper())
        e = ems_energy(imported.vehicle, cyc)
        row = {"cycle": name.upper(), "ems_terminal": e["terminal_wh_per_km"],
               "ems_traction": e["traction_wh_per_km"], "ems_km": e["km"]}
        if fsim is not None:
            f = fastsim_energy(fsim, fsim.Vehicle.from_file(str(veh_path)),
                               fsim.Cycle.from_file(str(cycle_files[name])))
            row.update(fastsim_terminal=f["terminal_wh_per_km"],
                       fastsim_traction=f["traction_wh_per_km"], fastsim_km=f["km"])
        rows.append(row)
    print(f"{'cycle':6s} {'ems terminal':>13s} {'FASTSim':>9s} {'diff':>7s}   "
          f"{'ems wheels':>10s} {'FASTSim':>9s} {'diff':>7s}   [Wh/km]")
    for r in rows:
        if "fastsim_terminal" in r:
            dt = 100 * (r["ems_terminal"] / r["fastsim_terminal"] - 1)
            dw = 100 * (r["ems_traction"] / r["fastsim_traction"] - 1)
            print(f"{r['cycle']:6s} {r['ems_terminal']:13.2f} {r['fastsim_terminal']:9.2f} "
                  f"{dt:+6.2f}%   {r['ems_traction']:10.2f} {r['fastsim_traction']:9.2f} "
                  f"{dw:+6.2f}%   (distance {r['ems_km']:.3f} / {r['fastsim_km']:.3f} km)")
        else:
            print(f"{r['cycle']:6s} {r['ems_terminal']:13.2f} {'-':>9s} {'-':>7s}   "
                  f"{r['ems_traction']:10.2f} {'-':>9s} {'-':>7s}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
