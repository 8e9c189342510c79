"""The hidden-effect suite: synthetic runs with one effect the diagnosis is not told about.

For every candidate effect, :func:`cases` draws its parameters at random
(fixed seeds) from the candidate's realistic range, on more than one
vehicle and cycle where the effect applies; clean runs (no effect) check
that the diagnosis says "no significant cause". :func:`run_suite` writes
each run to CSV, reads it back (the reader is part of the path), diagnoses
it with every candidate and returns one row per case; :func:`confusion`
tabulates hidden against named effects. ``tests/validation`` asserts the
rates; ``docs/diagnosis.md`` records the matrix.
"""

from __future__ import annotations

import tempfile
import time
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from ems.cycles import load as load_cycle
from ems.diagnosis.candidates import CANDIDATES
from ems.diagnosis.fitting import diagnose, held_out_gain
from ems.diagnosis.measured import read_measured
from ems.diagnosis.replay import ReplayModel
from ems.diagnosis.synth import _ParamContext, synthesize
from ems.presets import load_vehicle

#: (vehicle, cycle, start [s], stop [s], initial SOC, APU power command [W]) of each setting.
SETTINGS = {
    "fc": ("han_agv", "AGV", 0, 900, 0.6, 6000.0),
    "fc_microcab": ("microcab_h2ev", "UDDS", 0, 900, 0.7, 2000.0),
    "bev_city": ("bev", "UDDS", 0, 900, 0.8, None),
    "bev_mixed": ("bev", "WLTC3b", 300, 1200, 0.8, None),
    "phev": ("series_phev", "NEDC", 0, 1180, 0.45, None),
    "phev_city": ("series_phev", "UDDS", 0, 900, 0.45, None),
}
WHERE = {
    "battery_rc": ("bev_city", "phev"),
    "battery_resistance": ("fc", "bev_mixed"),
    "capacity_fade": ("fc", "bev_city"),
    "battery_thermal": ("fc", "bev_mixed"),
    "ocv_offset": ("fc", "bev_city"),
    "aux_constant": ("fc", "bev_mixed"),
    "aux_duty": ("fc", "bev_city"),
    "vehicle_mass": ("bev_city", "fc"),
    "rolling_resistance": ("bev_mixed", "fc"),
    "aero_drag": ("bev_mixed", "phev"),
    "road_grade": ("bev_city", "phev"),
    "regen_limited": ("bev_city", "bev_mixed"),
    "dcdc_bypass": ("story",),
    "fc_degradation": ("fc", "fc_microcab"),
    "apu_ramp": ("fc", "phev"),
    "cold_start": ("phev", "phev_city"),
    "motor_efficiency": ("bev_mixed", "fc"),
    "current_offset": ("fc", "bev_city"),
}
CLEAN = ("fc", "bev_city", "bev_mixed", "phev")
SIGNALS_EXTRA = ("battery_temp_c",)


@dataclass
class Case:
    hidden: str | None
    setting: str
    params: dict
    seed: int
    ambient_temp_c: float


def story_setup():
    """The seed 000 story: loaded AGV (2 kW extra auxiliaries), fixed 3.5 kW fuel cell.

    Returns (model vehicle with an ideal converter, true vehicle with the
    step-up bypass, cycle, initial SOC, fuel-cell power [W]). Starting at
    99 % SOC the battery voltage is above the stack voltage at 3.5 kW; as
    the battery discharges it falls below it in the second half of the two
    AGV cycles, and the converter stops converting (seed 000 sec. 4).
    """
    agv = load_vehicle("han_agv")
    loaded = replace(agv, name="han_agv_loaded",
                     auxiliary=replace(agv.auxiliary, constant_power_w=2000.0))
    model = replace(loaded, name="han_agv_ideal_dcdc",
                    dcdc=replace(agv.dcdc, step_up_bypass=False))
    return model, loaded, load_cycle("AGV").repeat(2), 0.99, 3500.0


def cases(per_effect: int | None = None, n_clean_each: int = 5, seed: int = 2026) -> list[Case]:
    """The suite's cases, parameters drawn from the realistic ranges (fixed seeds)."""
    rng = np.random.default_rng(seed)
    out = []
    for effect, settings in WHERE.items():
        chosen = settings if per_effect is None else settings[:per_effect]
        for setting in chosen:
            vehicle = story_setup()[0] if setting == "story" else \
                load_vehicle(SETTINGS[setting][0])
            params = {}
            for p in CANDIDATES[effect].parameters(_ParamContext(vehicle)):
                lo, hi = p.realistic
                params[p.name] = float(rng.uniform(lo, hi))
            ambient = float(rng.uniform(-5.0, 35.0))
            if effect == "battery_thermal":
                ambient = float(rng.uniform(-5.0, 10.0))  # a cold pack is the effect's premise
            out.append(Case(effect, setting, params, int(rng.integers(1 << 30)), ambient))
    for setting in CLEAN:
        for _ in range(n_clean_each):
            out.append(Case(None, setting, {}, int(rng.integers(1 << 30)),
                            float(rng.uniform(-5.0, 35.0))))
    return out


def synth_case(case: Case):
    """(model vehicle, synthetic run) of a case."""
    effects = {case.hidden: case.params} if case.hidden else {}
    if case.setting == "story":
        model, truth, cycle, soc0, power = story_setup()
        if case.hidden == "dcdc_bypass":
            effects = {}
            truth_vehicle = truth
        else:
            truth_vehicle = model
        run = synthesize(truth_vehicle, cycle, effects, seed=case.seed, initial_soc=soc0,
                         apu_power_w=power, ambient_temp_c=case.ambient_temp_c,
                         signals=_signals(model))
        run.meta["vehicle"] = model.name
        return model, run
    name, cycle_name, start, stop, soc0, power = SETTINGS[case.setting]
    vehicle = load_vehicle(name)
    cycle = load_cycle(cycle_name).slice(start, stop)
    run = synthesize(vehicle, cycle, effects, seed=case.seed, initial_soc=soc0,
                     apu_power_w=power, ambient_temp_c=case.ambient_temp_c,
                     signals=_signals(vehicle))
    return vehicle, run


def _signals(vehicle):
    from ems.diagnosis.synth import default_signals
    return default_signals(vehicle) + list(SIGNALS_EXTRA)


def run_case(case: Case, workdir: Path, max_effects: int = 1) -> dict:
    vehicle, run = synth_case(case)
    path = workdir / f"case_{case.seed}.csv"
    run.write(path)
    data = read_measured(path)
    model = ReplayModel(vehicle, data)
    t0 = time.perf_counter()
    diag = diagnose(model, max_effects=max_effects)
    wall = time.perf_counter() - t0
    top = diag.ranking[0] if diag.ranking else None
    named = diag.named[0] if diag.named else None
    row = {"hidden": case.hidden or "none", "setting": case.setting,
           "named": named or "none", "ranked_first": top.names[0] if top else "none",
           "runner_up": diag.ranking[1].names[0] if len(diag.ranking) > 1 else "none",
           "held_out_gain": held_out_gain(diag.nominal, top) if top else 0.0,
           "true": dict(case.params), "wall_s": wall, "ambient_temp_c": case.ambient_temp_c}
    if case.hidden:
        # The cost the true model reaches on the held-out blocks: what is left
        # when everything explainable is explained (noise, the generator's finer
        # step). Only a synthetic test knows it.
        from ems.diagnosis.candidates import knobs_for
        true_out = model.outputs(knobs_for({case.hidden: case.params}))
        true_cost = diag.objective.cost(true_out, diag.objective.test)
        row["true_model_held_out_gain"] = 1.0 - true_cost / diag.nominal.test_cost
        if top is not None:
            explainable = diag.nominal.test_cost - true_cost
            row["explained_fraction"] = ((diag.nominal.test_cost - top.test_cost) / explainable
                                         if explainable > 0 else float("nan"))
    if case.hidden and top is not None and top.names[0] == case.hidden:
        fitted = diag.final.values_dict() if diag.final is not None and \
            diag.final.names == (case.hidden,) else top.values_dict()
        row["fitted"] = fitted
        duration = float(model.data.time_s[-1])
        errors, weak = {}, {}
        for p in CANDIDATES[case.hidden].parameters(model):
            if not p.identifiable or p.name not in case.params:
                continue
            true = case.params[p.name]
            scale = abs(true) if abs(true) > 1e-9 else max(abs(p.upper), abs(p.lower))
            error = abs(fitted[p.name] - true) / scale
            # A time constant or period is identifiable only when the log holds
            # at least two of it (a 960 s RC time constant in a 1180 s log is not).
            short_enough = not p.name.endswith("_s") or true <= duration / 2
            (errors if short_enough else weak)[p.name] = error
        if case.hidden == "battery_rc" and "tau_s" in weak:
            # For t << tau the branch voltage is the charge over C1 = tau / R1:
            # R1 and tau trade off, C1 is what the data determine.
            c1_true = case.params["tau_s"] / case.params["r1_ohm"]
            c1_fit = fitted["tau_s"] / fitted["r1_ohm"]
            weak["r1_ohm"] = errors.pop("r1_ohm", np.nan)
            errors["c1_f"] = abs(c1_fit - c1_true) / c1_true
        row["parameter_errors"] = errors
        row["weakly_identified_errors"] = weak
    return row


def run_suite(case_list=None, max_effects: int = 1, progress=None) -> list[dict]:
    """Diagnose every case; one row each (see :func:`run_case`)."""
    case_list = cases() if case_list is None else case_list
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for i, case in enumerate(case_list):
            rows.append(run_case(case, Path(tmp), max_effects))
            if progress:
                progress(i, rows[-1])
    return rows


def confusion(rows) -> tuple[list[str], np.ndarray]:
    """Hidden (rows) x named (columns) counts; the label list includes ``none``."""
    labels = [n for n in list(WHERE) + ["none"]
              if any(r["hidden"] == n or r["named"] == n for r in rows)]
    matrix = np.zeros((len(labels), len(labels)), dtype=int)
    for r in rows:
        matrix[labels.index(r["hidden"]), labels.index(r["named"])] += 1
    return labels, matrix


def confusion_markdown(rows) -> str:
    labels, m = confusion(rows)
    short = {n: n.replace("_", " ") for n in labels}
    head = "| hidden \\ named | " + " | ".join(short[n] for n in labels) + " |"
    sep = "|---" * (len(labels) + 1) + "|"
    lines = [head, sep]
    for i, n in enumerate(labels):
        cells = [str(v) if v else "." for v in m[i]]
        lines.append(f"| {short[n]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def summary(rows) -> dict:
    """The suite's rates (the requirements of the issue)."""
    hidden = [r for r in rows if r["hidden"] != "none"]
    clean = [r for r in rows if r["hidden"] == "none"]
    first = [r for r in hidden if r["ranked_first"] == r["hidden"] and r["named"] == r["hidden"]]
    errs = [e for r in first for e in r.get("parameter_errors", {}).values()]
    gains = [r["held_out_gain"] for r in first]
    return {"cases": len(rows), "hidden_cases": len(hidden), "clean_cases": len(clean),
            "named_first_fraction": len(first) / max(len(hidden), 1),
            "clean_no_cause_fraction": sum(r["named"] == "none" for r in clean) / max(len(clean), 1),
            "parameters_checked": len(errs),
            "parameters_within_15_percent_fraction": (float(np.mean(np.array(errs) <= 0.15))
                                                      if errs else float("nan")),
            "min_held_out_gain": float(min(gains)) if gains else float("nan"),
            "min_explained_fraction": float(min(r.get("explained_fraction", np.nan)
                                                for r in first)) if first else float("nan"),
            "held_out_gain_at_least_half_fraction": (float(np.mean(np.array(gains) >= 0.5))
                                                     if gains else float("nan")),
            "wall_s": float(sum(r["wall_s"] for r in rows))}
