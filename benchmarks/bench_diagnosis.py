"""Benchmark: one diagnosis of a 1 h measured log with every candidate (issue 7: < 60 s).

The log: han_agv on the AGV cycle repeated to 3600 s, fuel cell at a fixed
6 kW command, a hidden battery-resistance rise (r0_scale 1.6), default sensor
noise, 1 s logging (``ems synth``). The diagnosis fits every applicable
candidate on the training blocks, ranks them on the held-out blocks, tries a
second effect on top of the winner (greedy selection) and refits the winner
on all samples (``diagnose(max_effects=2)``); the report is not written.

Baseline in the same run: the same diagnosis (same candidates, starts and
iterations) run the straightforward way: the plant rebuilt, demand and
tables, at every model evaluation, and the imposed control stepped by a
Python loop over the compiled plant step, which is what a custom supervisor
in ``ems.simulate``'s Python loop amounts to (``cache_plants=False,
loop="python"``). The diagnosis itself runs the replay as one compiled loop
and re-packs only the battery tables when only battery parameters change.
For reference, the single-start variant (``single_start=True``): fewer model
runs, but it is the multi-start that finds the duty cycle and the RC branch.
JIT warm-up (a first diagnosis of a short log) is outside all figures.

Run: ``python benchmarks/bench_diagnosis.py [--json]``.
"""

from __future__ import annotations

import argparse
import json
import platform
import tempfile
import time
from pathlib import Path


def _log(tmp: Path, duration_s: float, name: str) -> Path:
    from ems.cycles import load
    from ems.diagnosis import synthesize
    from ems.presets import load_vehicle
    vehicle = load_vehicle("han_agv")
    cycle = load("AGV").repeat_until(duration_s)
    run = synthesize(vehicle, cycle, {"battery_resistance": {"r0_scale": 1.6}}, seed=7,
                     initial_soc=0.6, apu_power_w=6000.0)
    return run.write(tmp / name)


def _diagnose(path, **kwargs):
    from ems.diagnosis import ReplayModel, diagnose, read_measured
    from ems.presets import load_vehicle
    cache = kwargs.pop("cache_plants", True)
    loop = kwargs.pop("loop", "compiled")
    t0 = time.perf_counter()
    model = ReplayModel(load_vehicle("han_agv"), read_measured(path), cache_plants=cache,
                        loop=loop)
    diag = diagnose(model, max_effects=2, **kwargs)
    return time.perf_counter() - t0, diag, model.n_evaluations


def main(argv=None) -> dict:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", action="store_true")
    args = parser.parse_args(argv)
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        _diagnose(_log(tmp, 600.0, "warm.csv"))          # JIT warm-up, caches
        path = _log(tmp, 3600.0, "hour.csv")
        wall, diag, evals = _diagnose(path)
        base_wall, base_diag, base_evals = _diagnose(path, cache_plants=False, loop="python")
        single_wall, single_diag, single_evals = _diagnose(path, single_start=True)
    out = {"machine": f"{platform.machine()}, Python {platform.python_version()}",
           "log_duration_s": 3600.0, "candidates_fitted": len(diag.ranking),
           "named": list(diag.named), "diagnosis_wall_s": wall, "model_evaluations": evals,
           "baseline_wall_s": base_wall, "baseline_model_evaluations": base_evals,
           "baseline_named": list(base_diag.named), "ratio": base_wall / wall,
           "single_start_wall_s": single_wall, "single_start_model_evaluations": single_evals,
           "single_start_named": list(single_diag.named),
           "target_s": 60.0, "target_met": wall < 60.0}
    if args.json:
        print(json.dumps(out, indent=2))
    else:
        print(f"machine: {out['machine']}")
        print(f"1 h log, {out['candidates_fitted']} candidates + greedy second effect: "
              f"{wall:6.1f} s ({evals} model runs), named {' + '.join(diag.named) or 'none'}")
        print(f"baseline: plant rebuilt per run, Python step loop  : {base_wall:6.1f} s "
              f"({base_evals} model runs), named {' + '.join(base_diag.named) or 'none'}")
        print(f"single start per candidate (for reference)         : {single_wall:6.1f} s "
              f"({single_evals} model runs), named {' + '.join(single_diag.named) or 'none'}")
        print(f"ratio {out['ratio']:.2f} x; target < 60 s: "
              f"{'met' if out['target_met'] else 'NOT met'}")
    return out


if __name__ == "__main__":
    main()
