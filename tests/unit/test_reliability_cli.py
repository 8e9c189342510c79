"""Issue 15: bad and extreme inputs across every command, table-driven.

Each case runs ``ems.cli.main`` in-process and asserts the exit status, the
words of the one-line message, that no traceback appears, and that no file
that existed before the run was lost or changed. Almost every case must be
refused before any computation, so the table runs in seconds.
"""

from __future__ import annotations


import hashlib
import math
import os
from pathlib import Path

import numpy as np
import pytest

from cli_json import cli_results
from ems.cli import main
from ems.strategies import REGISTRY
from ems.strategies.parameters import declared

# ------------------------------------------------------------------ fixtures
NEDC_LIKE = "time_s,speed_kmh\n" + "\n".join(f"{t},{v}" for t, v in
                                              [(0, 0), (1, 5), (2, 10), (3, 12), (4, 6), (5, 0)])

FILES = {
    "zero.csv": "time_s,speed_mps\n0,0\n1,0\n2,0\n",
    "one_row.csv": "time_s,speed_mps\n0,0\n",
    "fast_kmh.csv": "time_s,speed_kmh\n0,0\n1,500\n2,1000\n3,1000\n4,0\n",
    "neutral.csv": "time_s,speed_mps,gear\n0,0,0\n1,1,0\n2,2,0\n3,0,0\n",
    "gear_high.csv": "time_s,speed_mps,gear\n0,0,0\n1,1,1\n2,2,9\n3,2,9\n4,0,0\n",
    "nan.csv": "time_s,speed_mps\n0,0\n1,nan\n2,0\n",
    "backwards.csv": "time_s,speed_mps\n0,0\n2,1\n1,0\n",
    "binary.csv": "\x00\x01\x02",
    "good.csv": NEDC_LIKE,
    "existing.txt": "keep me\n",
    "passwd_like.csv": "root:x:0:0:root:/root:/bin/bash\n",
    "huge_speed.csv": "time_s,speed_mps\n0,0\n1,1e300\n2,0\n",
}


def _toml(data_edit=None, extra=""):
    """The series_phev preset as TOML text with an edit applied."""
    from ems.presets import preset_data
    import copy
    data = copy.deepcopy(preset_data("series_phev"))
    data.pop("variants", None)  # nested tables; the cases here edit the base sections
    if data_edit:
        data_edit(data)
    return _dump_toml(data) + extra


def _dump_toml(data) -> str:
    def value(v):
        if isinstance(v, bool):
            return "true" if v else "false"
        if isinstance(v, str):
            return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
        if isinstance(v, list):
            return "[" + ", ".join(value(x) for x in v) + "]"
        return repr(float(v)) if isinstance(v, float) else str(v)
    lines = [f"{k} = {value(v)}" for k, v in data.items() if not isinstance(v, dict)]
    for sec, body in data.items():
        if isinstance(body, dict):
            lines.append(f"[{sec}]")
            lines += [f'"{k}" = {value(v)}' if "." in k else f"{k} = {value(v)}"
                      for k, v in body.items()]
    return "\n".join(lines) + "\n"


def _set(section, key, val):
    def edit(d):
        d[section][key] = val
    return edit


def _qss(map_file):
    def edit(d):
        d["motor"] = {"model": "qss_map", "map_file": map_file, "limits_file": map_file}
    return edit


TOMLS = {
    "gears_empty.toml": _set("transmission", "gear_ratios", []),
    "gears_zero.toml": _set("transmission", "gear_ratios", [0.0]),
    "gears_negative.toml": _set("transmission", "gear_ratios", [9.0, -3.0]),
    "mass_zero.toml": _set("body", "mass_kg", 0),
    "soc_high.toml": lambda d: d.update(initial_soc=1.5),
    "speed_range.toml": _set("engine", "speed_range_rad_s", [1.0]),
    "speed_range_rev.toml": _set("engine", "speed_range_rad_s", [800.0, 100.0]),
    "unknown_key.toml": _set("body", "mass_kgg", 1000),
    "map_abs.toml": _qss("/etc/passwd"),
    "map_up.toml": _qss("../outside.csv"),
    "map_notmap.toml": _qss("passwd_like.csv"),
    "section_scalar.toml": lambda d: d.update(body=5),
    "gear_rule.toml": _set("transmission", "gear_rule", "sideways"),
    "dc_missing.toml": lambda d: d.update(default_cycle="NOPE_CYCLE"),
    # A relative cycle file is looked for beside the vehicle file, not in the working folder.
    "dc_file.toml": lambda d: d.update(default_cycle="no_such_cycle.csv"),
}


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    root = tmp_path_factory.mktemp("bad_inputs")
    work = root / "work"
    work.mkdir()
    for name, text in FILES.items():
        (work / name).write_text(text)
    (root / "outside.csv").write_text("speed,torque\n1,2\n")
    for name, edit in TOMLS.items():
        (work / name).write_text(_toml(edit))
    (work / "binary.toml").write_bytes(b"\xff\xfe\x00\x01TOML?")
    (work / "results_dir").mkdir()
    (work / "ro_dir").mkdir()
    (work / "plain_file").write_text("a file, not a folder\n")
    _mat_files(work)
    (work / "measured_bad.csv").write_text("time_s,speed_mps\n0,0\n1,nan\n")
    (work / "big_measured.csv").write_text("time_s,speed_mps\n" + "0,0\n" * 12000)
    (work / "long_measured.csv").write_text(
        "time_s,speed_mps\n" + "".join(f"{t},{1 + t % 5}\n" for t in range(300)))
    (work / "measured_outside.csv").write_text(
        "# vehicle: ../outside.toml\ntime_s,speed_mps,soc\n0,0,0.5\n1,1,0.5\n2,0,0.5\n")
    return work


def _mat_files(work):
    from scipy.io import savemat
    t = np.arange(6.0)
    v = np.array([0, 1, 2, 2, 1, 0.0])
    savemat(work / "empty.mat", {"T_z": np.zeros((0, 1)), "V_z": np.zeros((0, 1))})
    savemat(work / "mismatch.mat", {"T_z": t[:, None], "V_z": v[:4, None]})
    savemat(work / "string.mat", {"T_z": "abc", "V_z": v[:, None]})
    savemat(work / "nan_t.mat", {"T_z": np.array([0, 1, np.nan, 3, 4, 5.0])[:, None],
                                 "V_z": v[:, None]})
    savemat(work / "back_t.mat", {"T_z": np.array([0, 1, 2, 1.5, 4, 5.0])[:, None],
                                  "V_z": v[:, None]})
    savemat(work / "nan_g.mat", {"T_z": t[:, None], "V_z": v[:, None],
                                 "G_z": np.array([0, 1, np.nan, 1, 1, 0.0])[:, None]})
    savemat(work / "frac_g.mat", {"T_z": t[:, None], "V_z": v[:, None],
                                  "G_z": np.array([0, 1, 2.7, 1, 1, 0.0])[:, None]})
    savemat(work / "zero_v.mat", {"T_z": t[:, None], "V_z": np.zeros((6, 1))})
    (work / "broken.mat").write_bytes(b"MATLAB 5.0 MAT-file, not really")


# ----------------------------------------------------------------- the table
#: (argv, exit status, words the message must contain). "{d}" is the work folder.
CASES = [
    # --- argparse itself (exit 2, usage line)
    (["nonsense-command"], 2, ["invalid choice"]),
    (["dp", "--nx", "abc"], 2, ["invalid int value"]),
    (["bench", "--jobs", "two"], 2, ["invalid int value"]),
    (["simulate", "--initial-soc", "x"], 2, ["invalid float value"]),
    (["cycles", "frobnicate"], 2, ["invalid choice"]),
    # --- cycles
    (["cycles", "show"], 2, ["needs a cycle name"]),
    (["cycles", "show", "NEDCC"], 2, ["unknown drive cycle", "Did you mean"]),
    (["cycles", "show", ""], 2, ["needs a cycle name"]),
    (["simulate", "--cycle", ""], 2, ["empty cycle name"]),
    (["cycles", "show", "{d}/zero.csv"], 2, ["zero.csv", "never moves"]),
    (["cycles", "show", "{d}/one_row.csv"], 2, ["at least two"]),
    (["cycles", "show", "{d}/fast_kmh.csv"], 2, ["fast_kmh.csv", "1000 km/h"]),
    (["cycles", "show", "{d}/nan.csv"], 2, ["nan.csv", "line 3", "not a finite"]),
    (["cycles", "show", "{d}/backwards.csv"], 2, ["goes backwards"]),
    (["cycles", "show", "{d}/binary.csv"], 2, ["NUL bytes"]),
    (["cycles", "show", "{d}/missing.csv"], 2, ["missing.csv", "file not found"]),
    (["cycles", "show", "{d}/results_dir"], 2, ["is a folder"]),
    (["cycles", "show", "{d}/empty.mat"], 2, ["T_z", "is empty"]),
    (["cycles", "show", "{d}/mismatch.mat"], 2, ["V_z", "4 samples", "6"]),
    (["cycles", "show", "{d}/string.mat"], 2, ["T_z", "expected numbers"]),
    (["cycles", "show", "{d}/nan_t.mat"], 2, ["T_z", "sample 3", "not a finite"]),
    (["cycles", "show", "{d}/back_t.mat"], 2, ["T_z", "does not increase"]),
    (["cycles", "show", "{d}/nan_g.mat"], 2, ["G_z", "not a finite"]),
    (["cycles", "show", "{d}/frac_g.mat"], 2, ["G_z", "2.7", "non-negative integer"]),
    (["cycles", "show", "{d}/zero_v.mat"], 2, ["V_z", "never moves"]),
    (["cycles", "show", "{d}/broken.mat"], 2, ["broken.mat", "not a readable MATLAB"]),
    (["cycles", "show", "{d}/missing.mat"], 2, ["file not found"]),
    (["cycles", "show", "0xUDC"], 2, ["repeat count"]),
    (["cycles", "show", "100000xUDC"], 2, ["repeat count"]),
    (["cycles", "show", "2.5xNEDC"], 2, ["repeat count", "whole number"]),
    (["cycles", "show", "ECE15", "--plot", "{d}/x.xyz"], 2, ["--plot", "unsupported format"]),
    (["cycles", "show", "ECE15", "--plot", "{d}/nodir/x.png"], 2, ["--plot", "does not exist"]),
    (["cycles", "show", "ECE15", "--plot", "{d}/results_dir"], 2, ["--plot", "is a folder"]),
    (["cycles", "show", "ECE15", "--plot", ""], 2, ["--plot", "empty file name"]),
    (["cycles", "list", "NEDC"], 2, ["takes no name"]),
    # --- vehicles
    (["vehicles", "show"], 2, ["needs a preset name"]),
    (["vehicles", "show", "series_phevv"], 2, ["unknown vehicle", "Did you mean"]),
    (["vehicles", "show", "{d}/missing.toml"], 2, ["file not found"]),
    (["vehicles", "show", "{d}/binary.toml"], 2, ["binary.toml", "not a UTF-8"]),
    (["vehicles", "show", "{d}/results_dir"], 2, ["results_dir", "cannot read the file"]),
    (["vehicles", "show", "{d}/gears_empty.toml"], 2, ["transmission.gear_ratios",
                                                       "at least one gear"]),
    (["vehicles", "show", "{d}/gears_zero.toml"], 2, ["gear_ratios", "must be > 0"]),
    (["vehicles", "show", "{d}/gears_negative.toml"], 2, ["gear_ratios", "-3.0"]),
    (["vehicles", "show", "{d}/mass_zero.toml"], 2, ["body.mass_kg", "must be > 0"]),
    (["vehicles", "show", "{d}/soc_high.toml"], 2, ["initial_soc", "[0, 1]"]),
    (["vehicles", "show", "{d}/speed_range.toml"], 2, ["engine.speed_range_rad_s",
                                                       "two speeds"]),
    (["vehicles", "show", "{d}/speed_range_rev.toml"], 2, ["speed_range_rad_s", "low < high"]),
    (["vehicles", "show", "{d}/unknown_key.toml"], 2, ["unknown key", "body.mass_kg"]),
    (["vehicles", "show", "{d}/map_abs.toml"], 2, ["motor.map_file", "outside",
                                                   "--allow-map-paths"]),
    (["vehicles", "show", "{d}/map_up.toml"], 2, ["motor.map_file", "outside"]),
    (["vehicles", "show", "{d}/map_notmap.toml"], 2, ["not a QSS map", "content not shown"]),
    (["vehicles", "list", "x"], 2, ["takes no name"]),
    # --- strategies
    (["strategies", "show"], 2, ["needs a strategy name"]),
    (["strategies", "show", "ecmss"], 2, ["unknown strategy", "Did you mean 'ecms'"]),
    (["strategies", "list", "ecms"], 2, ["takes no name"]),
    # --- simulate
    (["simulate", "--cycle", "NEDCX"], 2, ["unknown drive cycle"]),
    (["simulate", "--vehicle", "nope"], 2, ["unknown vehicle"]),
    (["simulate", "--strategy", "nope"], 2, ["unknown strategy"]),
    (["simulate", "--initial-soc", "1.5"], 2, ["--initial-soc", "[0, 1]"]),
    (["simulate", "--initial-soc", "-0.1"], 2, ["--initial-soc", "[0, 1]"]),
    (["simulate", "--initial-soc", "nan"], 2, ["--initial-soc", "[0, 1]"]),
    (["simulate", "--param", "threshold_fraction"], 2, ["expected NAME=VALUE"]),
    (["simulate", "--param", "=3"], 2, ["expected NAME=VALUE"]),
    (["simulate", "--param", "threshold_fraction=abc"], 2, ["not a number"]),
    (["simulate", "--param", "threshhold_fraction=0.5"], 2, ["no parameter",
                                                            "threshold_fraction", "Valid"]),
    (["simulate", "--param", "threshold_fraction=0.5", "--param", "threshold_fraction=0.6"],
     2, ["given twice"]),
    (["simulate", "--strategy", "soc_band", "--param", "soc_on=0.6"], 2,
     ["soc_on", "must be <", "soc_off"]),
    (["simulate", "--strategy", "soc_band", "--param", "soc_on=0.5", "--param", "soc_off=0.4"],
     2, ["soc_on (0.5) must be < soc_off (0.4)"]),
    (["simulate", "--strategy", "power_follower", "--param", "min_power_w=9000", "--param",
      "max_power_w=5000"], 2, ["min_power_w", "max_power_w"]),
    (["simulate", "--strategy", "mpc_qp", "--param", "horizon=2.5"], 2, ["not a whole number"]),
    (["simulate", "--strategy", "mpc", "--param", "predictor=crystal_ball"], 2,
     ["not one of", "preview"]),
    (["simulate", "--strategy", "mpc", "--param", "jit=maybe"], 2, ["true or false"]),
    (["simulate", "--strategy", "mpc", "--param", "ipopt_options=1"], 2, ["Python only"]),
    (["simulate", "--strategy", "mpc_causal", "--param", "predictor=preview"], 2,
     ["not one of"]),
    (["simulate", "--strategy", "battery_only", "--param", "power_w=1"], 2,
     ["no parameter", "(none)"]),
    (["simulate", "--csv", "{d}/nodir/ts.csv"], 2, ["--csv", "does not exist"]),
    (["simulate", "--csv", "{d}/results_dir"], 2, ["--csv", "is a folder"]),
    (["simulate", "--csv", "{d}/ts.xlsx"], 2, ["--csv", "unsupported format"]),
    (["simulate", "--plot", "{d}/p.xlsx"], 2, ["--plot", "unsupported format"]),
    (["simulate", "--plot", "{d}/plain_file/p.png"], 2, ["--plot", "not a folder"]),
    (["simulate", "--cycle", "{d}/gear_high.csv"], 2, ["gear 9", "has 5 gears"]),
    (["simulate", "--cycle", "{d}/neutral.csv"], 2, ["gear 0 (neutral)", "gear_rule"]),
    (["dp", "--cycle", "{d}/neutral.csv"], 2, ["gear 0 (neutral)"]),
    (["simulate", "--vehicle", "{d}/gears_empty.toml"], 2, ["gear_ratios"]),
    # --- dp
    (["dp", "--nx", "1"], 2, ["--nx", ">= 3"]),
    (["dp", "--nu", "0"], 2, ["--nu", ">= 2"]),
    (["dp", "--nx", "-5"], 2, ["--nx", ">= 3"]),
    (["dp", "--cycle", "ECE15", "--nx", "10000000"], 2, ["GiB", "limit 2 GiB",
                                                          "--max-memory-gb"]),
    (["dp", "--cycle", "ECE15", "--nu", "70000", "--nx", "1000000"], 2, ["--max-memory-gb"]),
    (["dp", "--cycle", "ECE15", "--max-memory-gb", "0"], 2, ["--max-memory-gb", "> 0"]),
    (["dp", "--cycle", "ECE15", "--max-memory-gb", "-1"], 2, ["--max-memory-gb", "> 0"]),
    (["dp", "--vehicle", "han_agv", "--cycle", "ECE15", "--nx", "301"], 2,
     ["--nx", "two-state", "drop the flag"]),
    (["dp", "--vehicle", "microcab_h2ev", "--cycle", "ECE15", "--nu", "11"], 2,
     ["--nu", "two-state"]),
    (["dp", "--vehicle", "han_agv", "--convergence"], 2, ["--convergence", "two-state"]),
    (["dp", "--convergence", "--nx", "301"], 2, ["drop --nx"]),
    (["dp", "--convergence", "--plot", "{d}/c.png"], 2, ["drop --plot"]),
    (["dp", "--final-soc", "most"], 2, ["--final-soc", "initial, free or a number"]),
    (["dp", "--start-cost-g", "-1"], 2, ["--start-cost-g", ">= 0"]),
    (["dp", "--compare", "nope"], 2, ["unknown strategy"]),
    (["dp", "--plot", "{d}/dp.bmp"], 2, ["--plot", "unsupported format"]),
    (["dp", "--initial-soc", "2"], 2, ["--initial-soc"]),
    (["dp", "--cycle", "{d}/zero.csv"], 2, ["never moves"]),
    (["dp", "--vehicle", "nope"], 2, ["unknown vehicle"]),
    # --- bench
    (["bench", "--jobs", "0", "--out", "{d}/b"], 2, ["--jobs", ">= 1"]),
    # An empty list is a mistake, not the default matrix (it once ran the whole bench).
    (["bench", "--strategies", "", "--out", "{d}/b"], 2, ["--strategies", "empty name"]),
    (["bench", "--cycles", "", "--out", "{d}/b"], 2, ["--cycles", "empty name"]),
    (["bench", "--vehicles", "", "--out", "{d}/b"], 2, ["--vehicles", "empty name"]),
    (["bench", "--jobs", "-4", "--out", "{d}/b"], 2, ["--jobs", ">= 1"]),
    (["bench", "--out", "{d}/existing.txt"], 2, ["--out", "not a folder"]),
    (["bench", "--out", "{d}/nodir/deeper"], 2, ["--out", "does not exist"]),
    (["bench", "--out", ""], 2, ["--out", "empty folder name"]),
    (["bench", "--strategies", "ecmss", "--out", "{d}/b"], 2, ["unknown strategies ecmss"]),
    (["bench", "--strategies", "ecms,,thermostatic", "--out", "{d}/b"], 2, ["empty name"]),
    (["bench", "--strategies", "ecms,ecms", "--out", "{d}/b"], 2, ["given twice"]),
    (["bench", "--vehicles", "nope", "--cycles", "ECE15", "--out", "{d}/b"], 2,
     ["unknown vehicle"]),
    (["bench", "--vehicles", "bev", "--out", "{d}/b"], 2, ["no default cycle"]),
    (["bench", "--vehicles", "series_phev", "--cycles", "NEDCX", "--out", "{d}/b"], 2,
     ["unknown drive cycle"]),
    (["bench", "--vehicles", "series_phev", "--cycles", "ECE15", "--nx", "10000000", "--out",
      "{d}/b"], 2, ["--max-memory-gb"]),
    (["bench", "--vehicles", "han_agv", "--cycles", "AGV", "--nx", "301", "--out", "{d}/b"], 2,
     ["--nx", "two-state"]),
    (["bench", "--vehicles", "series_phev", "--cycles", "ECE15", "--resume", "--out",
      "{d}/results_dir"], 2, ["nothing to resume"]),
    (["bench", "--initial-soc", "1.2", "--out", "{d}/b"], 2, ["--initial-soc"]),
    # --- sweep
    (["sweep", "--out", "{d}/s"], 2, ["give at least one --param"]),
    (["sweep", "--param", "threshold_fraction", "--out", "{d}/s"], 2, ["expected NAME=lo:hi:n"]),
    (["sweep", "--param", "threshold_fraction=0.3:0.6", "--out", "{d}/s"], 2, ["lo:hi:n"]),
    (["sweep", "--param", "threshold_fraction=0.6:0.3:4", "--out", "{d}/s"], 2,
     ["from low to high"]),
    (["sweep", "--param", "threshold_fraction=0.3:0.6:0", "--out", "{d}/s"], 2, [">= 1"]),
    (["sweep", "--param", "threshold_fraction=0.3:0.6:2.5", "--out", "{d}/s"], 2,
     ["whole number"]),
    (["sweep", "--param", "threshold_fraction=0.3:nan:3", "--out", "{d}/s"], 2, ["finite"]),
    (["sweep", "--param", "threshold_fraction=0.5,0.5", "--out", "{d}/s"], 2, ["repeated"]),
    (["sweep", "--param", "threshold_fraction=0.5,nan", "--out", "{d}/s"], 2, ["finite"]),
    (["sweep", "--param", "threshold_fraction=0.5,x", "--out", "{d}/s"], 2, ["lo:hi:n"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--param", "threshold_fraction=0.6",
      "--out", "{d}/s"], 2, ["given twice"]),
    (["sweep", "--param", "threshold_fraction=-2,0.5", "--out", "{d}/s"], 2,
     ["threshold_fraction", "out of range"]),
    (["sweep", "--param", "soc_on=0.3,0.4", "--out", "{d}/s"], 2,
     ["no parameter 'soc_on'", "Valid"]),
    (["sweep", "--param", "body.mass_kg=0,1000", "--out", "{d}/s"], 2,
     ["body.mass_kg", "must be > 0"]),
    (["sweep", "--param", "body.mass_kg=-5", "--out", "{d}/s"], 2, ["body.mass_kg"]),
    (["sweep", "--param", "battery.capacity_ah=0", "--out", "{d}/s"], 2,
     ["battery.capacity_ah", "must be > 0"]),
    (["sweep", "--param", "battery.soc_min=1.5", "--out", "{d}/s"], 2, ["[0, 1]"]),
    (["sweep", "--param", "regen.fraction=2", "--out", "{d}/s"], 2, ["regen.fraction"]),
    (["sweep", "--param", "body.mass_kgg=1000", "--out", "{d}/s"], 2, ["did you mean"]),
    (["sweep", "--param", "engine.displacement_l=1", "--out", "{d}/s"], 2, ["cannot sweep"]),
    (["sweep", "--param", "threshold_fraction=0:1:1000000", "--out", "{d}/s"], 2,
     ["--max-runs", "limit"]),
    (["sweep", "--param", "threshold_fraction=0.1:1:1000", "--param",
      "target_speed_rad_s=100:500:1000", "--out", "{d}/s"], 2, ["1,000,000 runs", "--max-runs"]),
    (["sweep", "--param", "threshold_fraction=0.1:1:100000000", "--out", "{d}/s"], 2,
     ["--max-runs"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--max-runs", "0", "--out", "{d}/s"], 2,
     ["--max-runs", ">= 1"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--jobs", "0", "--out", "{d}/s"], 2,
     ["--jobs"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--jobs", "-4", "--out", "{d}/s"], 2,
     ["--jobs"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--dask-workers", "-1", "--out", "{d}/s"],
     2, ["--dask-workers", ">= 1"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--dask-workers", "0", "--out", "{d}/s"],
     2, ["--dask-workers"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--scheduler", "", "--out", "{d}/s"], 2,
     ["empty scheduler address"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--scheduler", "tcp://host", "--out",
      "{d}/s"], 2, ["malformed scheduler address"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--scheduler", "tcp://127.0.0.1:99999",
      "--out", "{d}/s"], 2, ["malformed", "port"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--scheduler", "http://127.0.0.1:8786",
      "--out", "{d}/s"], 2, ["malformed"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--scheduler", "tcp://127.0.0.1:8786",
      "--dask-workers", "2", "--out", "{d}/s"], 2, ["exclude each other"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--out", "{d}/existing.txt"], 2,
     ["--out", "not a folder"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--out", "{d}/nodir/s"], 2,
     ["does not exist"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--cycles", "ECE15,,EUDC", "--out",
      "{d}/s"], 2, ["empty name"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--cycles", "NEDCX", "--out", "{d}/s"], 2,
     ["unknown drive cycle"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--strategy", "nope", "--out", "{d}/s"],
     2, ["unknown strategy"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--resume", "--out", "{d}/results_dir"],
     2, ["nothing to resume"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--objective", "speed", "--out", "{d}/s"],
     2, ["invalid choice"]),
    # --- compare-forward
    (["compare-forward", "--dt", "0"], 2, ["--dt", "> 0"]),
    (["compare-forward", "--dt", "-0.01"], 2, ["--dt"]),
    (["compare-forward", "--dt", "nan"], 2, ["--dt"]),
    (["compare-forward", "--dt", "inf"], 2, ["--dt"]),
    (["compare-forward", "--cycle", "ECE15", "--dt", "1e-5"], 2, ["--max-steps", "limit"]),
    (["compare-forward", "--cycle", "ECE15", "--max-steps", "0"], 2, ["--max-steps"]),
    (["compare-forward", "--driver", "robot"], 2, ["--driver"]),
    (["compare-forward", "--dynamics", "warp_drive"], 2, ["warp_drive"]),
    (["compare-forward", "--param", "threshold_fraction=7"], 2, ["out of range"]),
    (["compare-forward", "--param", "nope=1"], 2, ["no parameter"]),
    (["compare-forward", "--initial-soc", "3"], 2, ["--initial-soc"]),
    (["compare-forward", "--cycle", "{d}/zero.csv"], 2, ["never moves"]),
    # --- synth
    (["synth", "-o", "{d}/nodir/run.csv"], 2, ["-o/--output", "does not exist"]),
    (["synth", "-o", "{d}/results_dir"], 2, ["is a folder"]),
    (["synth", "-o", "{d}/run.json"], 2, ["unsupported format"]),
    (["synth", "-o", "{d}/run.csv", "--sample-time-s", "0"], 2, ["--sample-time-s"]),
    (["synth", "-o", "{d}/run.csv", "--sample-time-s", "-1"], 2, ["--sample-time-s"]),
    (["synth", "-o", "{d}/run.csv", "--duration-s", "0"], 2, ["--duration-s"]),
    (["synth", "-o", "{d}/run.csv", "--duration-s", "inf"], 2, ["--duration-s"]),
    (["synth", "-o", "{d}/run.csv", "--duration-s", "86400", "--sample-time-s", "0.1"], 2,
     ["--max-samples", "864,000"]),
    (["synth", "-o", "{d}/run.csv", "--initial-soc", "7"], 2, ["--initial-soc"]),
    (["synth", "-o", "{d}/run.csv", "--apu-power-w", "-5"], 2, ["--apu-power-w"]),
    (["synth", "-o", "{d}/run.csv", "--ambient-temp-c", "500"], 2, ["ambient temperature"]),
    (["synth", "-o", "{d}/run.csv", "--vehicle", "nope"], 2, ["unknown vehicle"]),
    (["synth", "-o", "{d}/run.csv", "--cycle", "nope"], 2, ["unknown drive cycle"]),
    (["synth", "-o", "{d}/run.csv", "--max-samples", "1"], 2, ["--max-samples", ">= 2"]),
    (["synth", "-o", "{d}/run.csv", "--effect", "battery_rc:r1=-1"], 2,
     ["battery_rc", "r1_ohm = -1", "outside"]),
    (["synth", "-o", "{d}/run.csv", "--effect", "battery_rc:r1=nan"], 2, ["outside"]),
    (["synth", "-o", "{d}/run.csv", "--effect", "bogus"], 2, ["unknown effect"]),
    # --- diagnose
    (["diagnose", "--measured", "{d}/missing.csv", "--report", "{d}/r"], 2,
     ["missing.csv"]),
    (["diagnose", "--measured", "{d}/measured_bad.csv", "--report", "{d}/r"], 2,
     ["measured_bad.csv"]),
    (["diagnose", "--measured", "{d}/measured_outside.csv", "--report", "{d}/r"], 2,
     ["outside the CSV's folder", "--vehicle"]),
    (["diagnose", "--measured", "{d}/good.csv", "--report", "{d}/existing.txt"], 2,
     ["--report", "not a folder"]),
    (["diagnose", "--measured", "{d}/good.csv", "--report", "{d}/nodir/r"], 2,
     ["--report", "does not exist"]),
    (["diagnose", "--measured", "{d}/good.csv", "--report", "{d}/r", "--max-effects", "0"],
     2, ["--max-effects"]),
    (["diagnose", "--measured", "{d}/good.csv", "--report", "{d}/r", "--initial-soc", "2"],
     2, ["--initial-soc"]),
    (["diagnose", "--measured", "{d}/good.csv", "--report", "{d}/r", "--max-samples", "1"],
     2, ["--max-samples", ">= 2"]),
    (["diagnose", "--measured", "{d}/big_measured.csv", "--report", "{d}/r", "--max-samples",
      "100"], 2, ["--max-samples", "rows of up to 400 bytes"]),
    (["diagnose", "--measured", "{d}/long_measured.csv", "--report", "{d}/r",
      "--max-samples", "100", "--vehicle", "han_agv"], 2, ["--max-samples", "samples, limit 100"]),
    # --- the new CLI features (issue 16), second pass of issue 15
    # --set: read as TOML reads a value, so nan/inf are numbers and refused as not finite.
    (["simulate", "--cycle", "ECE15", "--set", "body.mass_kg=nan"], 2,
     ["body.mass_kg", "must be finite"]),
    (["simulate", "--cycle", "ECE15", "--set", "body.mass_kg=inf"], 2, ["must be finite"]),
    (["simulate", "--cycle", "ECE15", "--set", "body.mass_kg=-inf"], 2, ["must be finite"]),
    (["simulate", "--cycle", "ECE15", "--set", "body.mass_kg=true"], 2,
     ["expected a number, got a boolean"]),
    # Fields below a section (the genset's engine) pass the file's checks too.
    (["simulate", "--cycle", "ECE15", "--set", "genset.engine.idle_power_w=nan"], 2,
     ["genset.engine.idle_power_w", "must be finite"]),
    (["simulate", "--cycle", "ECE15", "--set", "genset.engine.idle_power_w=-5"], 2,
     ["idle_power_w", "must be >= 0"]),
    (["simulate", "--cycle", "ECE15", "--set", "genset.generator.inertia_kg_m2=-1"], 2,
     ["inertia_kg_m2", "must be >= 0"]),
    # The genset's coupling: 700 % efficiency ran; a zero ratio ended in ZeroDivisionError.
    (["simulate", "--cycle", "ECE15", "--set", "genset.transmission.efficiency=7"], 2,
     ["genset.transmission.efficiency=7", "must be in (0, 1]"]),
    (["simulate", "--cycle", "ECE15", "--set", "genset.transmission.gear_ratios=[0]"], 2,
     ["genset.transmission.gear_ratios", "ratios must be > 0"]),
    (["simulate", "--cycle", "ECE15", "--set", "battery.level=rocket"], 2,
     ["must be rint, thevenin or thermal"]),
    (["simulate", "--cycle", "ECE15", "--set", "battery.description=5"], 2,
     ["battery.description", "expected text"]),
    (["simulate", "--cycle", "ECE15", "--set", "transmission.gear_rule=sideways"], 2,
     ["gear_rule", "must be auto, cycle or least_loss"]),
    (["simulate", "--cycle", "ECE15", "--set", "body.mass_kg.x=5"], 2,
     ["'body.mass_kg' is a field, not a section"]),
    (["simulate", "--cycle", "ECE15", "--set", "body..mass_kg=5"], 2, ["empty name part"]),
    (["simulate", "--cycle", "ECE15", "--set", ".mass_kg=5"], 2, ["empty name part"]),
    (["dp", "--cycle", "ECE15", "--set", "battery.capacity_ah=nan"], 2, ["must be finite"]),
    (["compare-forward", "--cycle", "ECE15", "--set", "body.mass_kg=inf"], 2,
     ["must be finite"]),
    (["bench", "--vehicles", "series_phev", "--cycles", "ECE15", "--set",
      "genset.engine.idle_power_w=nan", "--out", "{d}/b"], 2, ["must be finite"]),
    # Vehicle files: string choices are checked, a section is a table.
    (["vehicles", "show", "{d}/gear_rule.toml"], 2, ["transmission.gear_rule", "sideways",
                                                     "must be auto, cycle or least_loss"]),
    (["vehicles", "show", "{d}/section_scalar.toml"], 2,
     ["'body' is a section", "expected a table [body]"]),
    # default_cycle: the error names the vehicle file's key, not a --cycle never given.
    (["simulate", "--vehicle", "{d}/dc_missing.toml"], 2,
     ["dc_missing.toml (default_cycle = 'NOPE_CYCLE')", "unknown drive cycle", "give --cycle"]),
    (["dp", "--vehicle", "{d}/dc_missing.toml"], 2, ["default_cycle"]),
    (["compare-forward", "--vehicle", "{d}/dc_missing.toml"], 2, ["default_cycle"]),
    (["simulate", "--vehicle", "{d}/dc_file.toml"], 2,
     ["{d}/no_such_cycle.csv", "file not found", "default_cycle"]),
    # --speed-unit with a file that is not there: the reader's message, not "not a file".
    (["cycles", "show", "{d}/missing.csv", "--speed-unit", "kmh"], 2, ["file not found"]),
    (["simulate", "--cycle", "{d}/missing.mat", "--speed-unit", "kmh"], 2, ["file not found"]),
    (["cycles", "show", "{d}/huge_speed.csv"], 2, ["1e+300 m/s", "beyond any vehicle"]),
    # Output paths.
    (["cycles", "show", "ECE15", "--plot", "-"], 2, ["--plot", "standard output"]),
    (["simulate", "--cycle", "ECE15", "--csv", "-"], 2, ["--csv", "standard output"]),
    (["cycles", "show", "ECE15", "--plot", "{d}/" + "x" * 300 + ".png"], 2,
     ["--plot", "too long"]),
    (["simulate", "--cycle", "ECE15", "--parquet", "{d}/nodir/x.parquet"], 2,
     ["--parquet", "does not exist"]),
    (["simulate", "--cycle", "ECE15", "--parquet", "{d}/x.csv"], 2,
     ["--parquet", "unsupported format"]),
    (["cycles", "show", "ECE15", "--plot", "{d}/p.png", "--dpi", "nan"], 2, ["--dpi"]),
    (["cycles", "show", "ECE15", "--plot", "{d}/p.png", "--dpi", "1e9"], 2, ["--dpi"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--dpi", "0", "--out", "{d}/s"], 2,
     ["--dpi"]),
    # A folder whose mode bits allow writing (root, a read-only mount, /proc) but
    # where no file can be made: the probe finds it before computing.
    *([(["cycles", "show", "ECE15", "--plot", "/proc/x.png"], 2,
        ["--plot", "cannot write in folder /proc"]),
       (["bench", "--vehicles", "series_phev", "--cycles", "ECE15", "--out", "/proc/b"], 2,
        ["--out", "cannot write in folder /proc"])] if Path("/proc/self").exists() else []),
    # '' switched every dynamic off, as 'none' does, without a word.
    (["compare-forward", "--cycle", "ECE15", "--dynamics", ""], 2, ["--dynamics", "empty name"]),
    (["compare-forward", "--cycle", "ECE15", "--dynamics", "apu_start,,genset_ramp"], 2,
     ["--dynamics", "empty name"]),
    (["compare-forward", "--cycle", "ECE15", "--dynamics", "apu_start,apu_start"], 2,
     ["apu_start given twice"]),
    # Devices and pipes: /dev/zero has size 0 (passing the size checks) and never ends;
    # reading it once filled 5.7 GB in seconds (diagnose) or was killed (cycles show).
    *([(["cycles", "show", "/dev/zero"], 2, ["/dev/zero", "not a regular file"]),
       (["simulate", "--cycle", "/dev/zero", "--speed-unit", "kmh"], 2, ["not a regular file"]),
       (["vehicles", "show", "/dev/zero"], 2, ["not a regular file"]),
       (["diagnose", "--measured", "/dev/zero", "--vehicle", "han_agv", "--report", "{d}/r"], 2,
        ["--measured", "not a regular file"])] if Path("/dev/zero").exists() else []),
    # --dpi 2400 on a raster plot drew 166 million pixels (2.5 GB, 61 s) for one cycle.
    (["simulate", "--cycle", "ECE15", "--plot", "{d}/p.png", "--dpi", "2400"], 2,
     ["--dpi", "441 million pixels", "limit 40 million", "vector format"]),
    (["bench", "--vehicles", "series_phev", "--cycles", "ECE15", "--dpi", "1000", "--out",
      "{d}/b"], 2, ["--dpi", "million pixels"]),
    (["sweep", "--param", "threshold_fraction=0.5", "--dpi", "1000", "--out", "{d}/s"], 2,
     ["--dpi", "million pixels"]),
    # dp flags checked before the vehicle is built (the SOC-only DP needs nx >= 3).
    (["dp", "--cycle", "ECE15", "--nx", "2"], 2, ["--nx", ">= 3"]),
    (["bench", "--vehicles", "series_phev", "--cycles", "ECE15", "--nx", "2", "--out",
      "{d}/b"], 2, ["--nx", ">= 3"]),
    (["dp", "--cycle", "ECE15", "--start-cost-g", "inf"], 2, ["--start-cost-g", "finite"]),
    (["dp", "--cycle", "ECE15", "--start-cost-g", "nan"], 2, ["--start-cost-g"]),
    (["dp", "--cycle", "ECE15", "--final-soc", "inf"], 2, ["final SOC inf",
                                                            "outside the battery's window"]),
    # A cycle file in bench ran every pair, then failed writing the SOC plot.
    (["bench", "--vehicles", "series_phev", "--cycles", "{d}/good.csv", "--out", "{d}/b"], 2,
     ["--cycles", "good.csv", "bundled cycles"]),
    (["diagnose", "--measured", "{d}/good.csv", "--report", "{d}/r"], 2,
     ["good.csv, parameter '--vehicle'", "no vehicle"]),
]


def _strategy_param_cases():
    """For every declared numeric parameter with a range: a value below/above it and NaN."""
    cases = []
    for name, cls in sorted(REGISTRY.items()):
        for p in declared(cls):
            if p.kind not in ("float", "int"):
                continue
            bad = ["nan"]
            if p.low is not None:
                bad.append(f"{p.low - 1:g}" if not p.low_open else f"{p.low:g}")
            if p.high is not None:
                bad.append(repr(p.high + 1))
            for value in bad:
                words = ["not a finite"] if value == "nan" else ["out of range", p.name]
                cases.append((["simulate", "--strategy", name, "--param",
                               f"{p.name}={value}"], 2, words))
    return cases


ALL_CASES = CASES + _strategy_param_cases()


def _snapshot(folder: Path) -> dict:
    out = {}
    for path in folder.rglob("*"):
        if path.is_file():
            out[path] = hashlib.sha256(path.read_bytes()).hexdigest()
    return out


def test_the_table_has_at_least_150_cases():
    assert len(ALL_CASES) >= 150, len(ALL_CASES)


@pytest.mark.parametrize("argv, status, words", ALL_CASES,
                         ids=[" ".join(c[0])[:80] for c in ALL_CASES])
def test_bad_input_gives_one_line_status_and_keeps_files(files, capsys, monkeypatch, argv,
                                                         status, words):
    monkeypatch.chdir(files)
    before = _snapshot(files)
    argv = [a.replace("{d}", str(files)) for a in argv]
    try:
        code = main(argv)
    except SystemExit as exc:  # argparse's own usage errors
        code = exc.code
    captured = capsys.readouterr()
    err = captured.err
    assert code == status, (code, err, captured.out[-500:])
    assert "Traceback" not in err and "Traceback" not in captured.out
    for word in words:
        word = word.replace("{d}", str(files))
        assert word in err, (word, err)
    # One line of message (argparse prints its usage line before it).
    lines = [line for line in err.splitlines() if line.startswith("ems")]
    assert len(lines) >= 1 and "error" in lines[-1]
    # Nothing that existed was lost or changed; a refused run writes no result.
    after = _snapshot(files)
    for path, digest in before.items():
        assert after.get(path) == digest, f"{path} lost or changed"
    new = [p for p in after if p not in before and p.name != "manifest.json"]
    assert not new, new


def test_passwd_content_is_never_echoed(files, capsys, monkeypatch):
    monkeypatch.chdir(files)
    assert main(["vehicles", "show", str(files / "map_notmap.toml")]) == 2
    assert main(["vehicles", "show", str(files / "map_abs.toml")]) == 2
    # The same file given as a drive cycle or as measured data: described, not quoted.
    assert main(["cycles", "show", str(files / "passwd_like.csv")]) == 2
    assert main(["diagnose", "--measured", str(files / "passwd_like.csv")]) == 2
    err = capsys.readouterr().err
    assert "root:x" not in err and "/bin/bash" not in err
    assert err.count("passwd_like.csv") >= 2 and "is this a drive-cycle CSV?" in err
    assert err.count("not a column name") >= 2


def test_header_is_quoted_only_when_it_is_column_names(tmp_path):
    from ems.cycles import read_csv
    from ems.errors import header_for_message
    assert header_for_message(["t", "speed_kmh", "Geschwindigkeit (km/h)"]) == (
        "header is: t, speed_kmh, Geschwindigkeit (km/h)")
    assert "root" not in header_for_message(["root:x:0:0:root:/root:/bin/bash"])
    # A real header with one non-ASCII name is still a header: that column is
    # ignored with a warning, the cycle is read.
    path = tmp_path / "c.csv"
    path.write_text("time_s,speed_mps,Geschwindigkeit_é\n0,0,1\n1,1,1\n2,0,1\n")
    with pytest.warns(UserWarning, match="Geschwindigkeit_é"):
        cycle = read_csv(path)
    assert cycle.time_s.tolist() == [0.0, 1.0, 2.0]


def test_map_paths_flag_allows_an_outside_file(files, capsys, monkeypatch):
    """--allow-map-paths lifts the folder restriction: the outside file is then read
    (and refused as not a map, still without its content)."""
    monkeypatch.chdir(files)
    monkeypatch.delenv("EMS_ALLOW_MAP_PATHS", raising=False)
    code = main(["--allow-map-paths", "vehicles", "show", str(files / "map_up.toml")])
    os.environ.pop("EMS_ALLOW_MAP_PATHS", None)
    err = capsys.readouterr().err
    assert code == 2 and "outside the vehicle file's folder" not in err
    assert "not a QSS map" in err
    assert "speed,torque" not in err


def test_debug_shows_the_traceback(files, monkeypatch):
    monkeypatch.chdir(files)
    from ems.errors import EmsInputError
    with pytest.raises(EmsInputError, match="unknown drive cycle"):
        main(["cycles", "show", "NEDCX", "--debug"])


def test_environment_errors_exit_1_interrupts_130(files, capsys, monkeypatch):
    import ems.cli
    monkeypatch.chdir(files)

    def raiser(exc):
        def run(args):
            raise exc
        return run
    for exc, code, words in (
            (PermissionError(13, "Permission denied", "/x/y.csv"), 1, "/x/y.csv: Permission"),
            (MemoryError(), 1, "out of memory"),
            (OSError(28, "No space left on device", "out.csv"), 1, "No space left"),
            (KeyboardInterrupt(), 130, "interrupted"),
            (RuntimeError("dask went away"), 1, "unexpected error: RuntimeError")):
        monkeypatch.setattr(ems.cli, "cmd_cycles", raiser(exc))
        assert main(["cycles"]) == code
        err = capsys.readouterr().err
        assert words in err and "Traceback" not in err


def test_broken_pipe_is_quiet(files, capsys, monkeypatch):
    import ems.cli

    def run(args):
        raise BrokenPipeError(32, "Broken pipe")
    monkeypatch.setattr(ems.cli, "cmd_vehicles", run)
    monkeypatch.setattr(ems.cli, "_quiet_broken_pipe", lambda: None)  # keep pytest's stdout
    assert main(["vehicles"]) == 1
    assert capsys.readouterr().err == ""


def test_bundled_names_win_over_same_named_files(files, capsys, monkeypatch):
    monkeypatch.chdir(files)
    (files / "NEDC").mkdir(exist_ok=True)
    (files / "series_phev").write_text("not a vehicle\n")
    try:
        assert main(["cycles", "show", "NEDC", "--json"]) == 0
        assert '"name": "NEDC"' in capsys.readouterr().out
        assert main(["vehicles", "show", "series_phev", "--json"]) == 0
        assert '"series_phev"' in capsys.readouterr().out
        # ...unless the argument looks like a path.
        assert main(["cycles", "show", "./NEDC"]) == 2
        assert "is a folder" in capsys.readouterr().err
    finally:
        (files / "NEDC").rmdir()
        (files / "series_phev").unlink()


def test_plot_without_suffix_prints_the_path_written(files, capsys, monkeypatch):
    monkeypatch.chdir(files)
    assert main(["cycles", "show", "ECE15", "--plot", str(files / "plotfile")]) == 0
    out = capsys.readouterr().out
    assert f"plot written to {files / 'plotfile.png'}" in out
    assert (files / "plotfile.png").stat().st_size > 1000
    assert not (files / "plotfile").exists()
    # Overwriting is announced, and no temporary file is left behind.
    assert main(["cycles", "show", "ECE15", "--plot", str(files / "plotfile.png")]) == 0
    assert "overwriting" in capsys.readouterr().err
    assert not list(files.glob(".plotfile*"))
    (files / "plotfile.png").unlink()


def test_sweep_values_are_increasing():
    from ems.sweep import parse_values
    assert parse_values("5,1,2", "x") == [1.0, 2.0, 5.0]


def test_json_never_holds_nan(files, capsys, monkeypatch):
    import json
    from ems import io_safety
    text = io_safety.dumps({"a": math.nan, "b": [math.inf, 1.0], "c": {"d": -math.inf}})
    data = json.loads(text)
    assert data["a"] is None and "not a number" in data["a_null_reason"]
    assert data["b"] == [None, 1.0] and data["c"]["d"] is None
    assert "NaN" not in text and "Infinity" not in text


def test_strategies_command_prints_declarations(capsys):
    assert main(["strategies", "--json"]) == 0
    rows = cli_results(capsys.readouterr().out)
    assert {r["name"] for r in rows} == set(REGISTRY)
    assert main(["strategies", "show", "soc_band", "--json"]) == 0
    info = cli_results(capsys.readouterr().out)
    soc_on = next(p for p in info["parameters"] if p["parameter"] == "soc_on")
    assert soc_on["unit"] == "-" and soc_on["range"] == "[0, 1]" and soc_on["default"] == 0.4
    assert "soc_on < soc_off" in info["rules"]
    # Every constructor keyword is declared, and every declaration is a keyword.
    import inspect
    for name, cls in REGISTRY.items():
        keywords = {k for k in inspect.signature(cls.__init__).parameters
                    if k not in ("self", "kwargs")}
        names = {p.name for p in declared(cls)}
        assert keywords <= names, (name, keywords - names)
        for p in declared(cls):
            if p.default is not None and p.kind in ("float", "int"):
                p.check(p.default, name)  # the defaults lie in their own ranges


def test_policy_width_follows_the_control_count():
    from ems.dp.solver import policy_dtype
    assert policy_dtype(101) == np.uint16 and policy_dtype(65536) == np.uint16
    assert policy_dtype(65537) == np.uint32
    assert np.iinfo(policy_dtype(70000)).max >= 69999


def test_compare_forward_says_undefined_not_nan(files, capsys, monkeypatch):
    """On ECE15 the thermostat never starts the genset: 0 L against 0 L is undefined,
    once printed as "+nan %"."""
    monkeypatch.chdir(files)
    assert main(["compare-forward", "--cycle", "ECE15", "--dynamics", "none"]) == 0
    out = capsys.readouterr().out
    assert "nan" not in out.lower()
    assert "forward vs QSS: undefined (the QSS run's consumption is 0)" in out


def test_a_named_pipe_is_refused_not_waited_on(tmp_path, capsys):
    if not hasattr(os, "mkfifo"):
        pytest.skip("no named pipes here")
    fifo = tmp_path / "cycle.csv"
    os.mkfifo(fifo)  # opening it for reading would block until a writer comes
    assert main(["cycles", "show", str(fifo)]) == 2
    assert "not a regular file" in capsys.readouterr().err
