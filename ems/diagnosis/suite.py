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


# --------------------------------------------------------------------------
# The honest-verdict suite: truth from a generator that is not the replay,
# two-effect look-alikes, effects the library does not have, bad data.

#: Settings of the honest suite (as :data:`SETTINGS`); ``fc_full``: the whole AGV cycle.
HONEST_SETTINGS = {**SETTINGS, "fc_full": ("han_agv", "AGV", 0, None, 0.6, 6000.0)}

#: Effects the candidate library does not have, applied to the truth's sensors:
#: name -> (description, default parameters).
OUT_OF_LIBRARY = {
    "h2_meter_gain": ("hydrogen flow meter reads gain x the true flow", {"gain": 1.05}),
    "current_delay": ("battery current logged delay_s late against every other signal",
                      {"delay_s": 2.0}),
    "compressor_shutdown": ("the forward model's air-compressor over-temperature shutdown "
                            "(seed 000 sec. 4): the fuel cell stops until it has cooled", {}),
}


@dataclass
class HonestCase:
    """One case of the honest suite.

    Attributes
    ----------
    label : str
        Short name (the issue's failure list uses its own words).
    setting : str
        Key of :data:`HONEST_SETTINGS`.
    effects : dict
        Library effects hidden in the truth {candidate: {parameter: value}}.
    outside : dict
        Out-of-library effects {name of :data:`OUT_OF_LIBRARY`: parameters}.
    expect : tuple
        Effects a correct diagnosis names (order-free); ``("unexplained",)``
        when no candidate describes the truth, ``()`` for a clean run,
        ``("data_problem",)`` for a broken file.
    generator : str
        ``forward`` (the forward-dynamic model) or ``plant``.
    corrupt : str
        ``""``, ``drop_rows`` (60 rows deleted) or ``kmh`` (speed in km/h under speed_mps).
    """

    label: str
    setting: str
    effects: dict
    outside: dict
    expect: tuple
    generator: str = "forward"
    corrupt: str = ""
    seed: int = 0
    ambient_temp_c: float = 20.0


def _outside_wrapper(generator, outside: dict, fine_step_s: float):
    """``generator`` with the out-of-library sensor effects applied to its output."""
    def wrapped(cycle, vehicle, knobs, control, soc0, temp_k, ambient_k, grade, names, cap):
        out = generator(cycle, vehicle, knobs, control, soc0, temp_k, ambient_k, grade, names,
                        cap)
        for name, p in outside.items():
            if name == "h2_meter_gain" and "h2_rate_gps" in out:
                out["h2_rate_gps"] = out["h2_rate_gps"] * p["gain"]
            elif name == "current_delay" and "battery_current_a" in out:
                k = int(round(p["delay_s"] / fine_step_s))
                i = out["battery_current_a"]
                out["battery_current_a"] = np.concatenate((np.full(k, i[0]), i[:-k]))
        return out
    return wrapped


#: The failure list's current-sensor gain (issue 13): the sensor reads 1.03 x the current.
GAIN_3_PERCENT = {"current_gain": 0.03}


def _expect_outside(name: str) -> tuple:
    # Should the library gain the effect (a current-gain candidate), naming it is right.
    return (name,) if name in CANDIDATES else ("unexplained",)


def honest_cases(seed: int = 2026, size: str = "full") -> list:
    """The honest suite's cases (``size="test"``: the fixed subset the test suite runs).

    The issue's failure list first (each as reported), then every look-alike
    pair hidden together, out-of-library effects, single effects on the
    forward truth and clean forward runs.
    """
    rng = np.random.default_rng(seed)
    s = lambda: int(rng.integers(1 << 30))  # noqa: E731
    out = [
        # The failure list of issue 13, as reported.
        HonestCase("3 % current-sensor gain", "bev_city", {"current_gain": GAIN_3_PERCENT}, {},
                   ("current_gain",), seed=s()),
        HonestCase("missing 600 W load, han_agv, full AGV cycle", "fc_full",
                   {"aux_constant": {"aux_power_w": 600.0}}, {}, ("aux_constant",), seed=s()),
        HonestCase("mass +8 % on a BEV", "bev_city", {"vehicle_mass": {"mass_scale": 1.08}}, {},
                   ("vehicle_mass",), seed=s()),
        HonestCase("mass and drag together", "bev_mixed",
                   {"vehicle_mass": {"mass_scale": 1.25}, "aero_drag": {"cd_scale": 1.4}}, {},
                   ("vehicle_mass", "aero_drag"), seed=s()),
        HonestCase("halved regeneration and a less efficient motor", "bev_city",
                   {"regen_limited": {"regen_fraction": 0.5},
                    "motor_efficiency": {"motor_efficiency_scale": 0.9}}, {},
                   ("regen_limited", "motor_efficiency"), generator="plant", seed=s()),
        HonestCase("60 rows deleted from a clean run", "bev_city", {}, {}, (), corrupt="drop_rows",
                   seed=s()),
        HonestCase("speed in km/h under speed_mps", "bev_city", {}, {}, ("data_problem",),
                   corrupt="kmh", seed=s()),
        HonestCase("clean forward run", "fc", {}, {}, (), seed=s()),
        HonestCase("clean forward run, full AGV cycle", "fc_full", {}, {}, (), seed=s()),
        HonestCase("outside the library: compressor shutdown", "fc_full", {},
                   {"compressor_shutdown": {}}, ("unexplained",), seed=s()),
    ]
    if size == "test":
        return out
    # Every look-alike pair of docs/diagnosis.md, hidden together.
    pairs = [
        ("fc", {"rolling_resistance": {"crr_scale": 1.5}, "aero_drag": {"cd_scale": 1.8}},
         "forward"),
        ("fc", {"battery_resistance": {"r0_scale": 1.6}, "battery_thermal":
                {"temp_beta_per_k": 0.03}}, "forward"),
        ("bev_city", {"capacity_fade": {"capacity_scale": 0.8},
                      "battery_rc": {"r1_ohm": 0.04, "tau_s": 300.0}}, "forward"),
        ("bev_city", {"vehicle_mass": {"mass_scale": 1.3},
                      "motor_efficiency": {"motor_efficiency_scale": 0.9}}, "plant"),
        ("fc", {"current_offset": {"current_offset_a": 2.5},
                "aux_constant": {"aux_power_w": 500.0}}, "forward"),
        ("bev_city", {"aero_drag": {"cd_scale": 1.5},
                      "aux_duty": {"high_power_w": 900.0, "period_s": 400.0, "duty": 0.4,
                                   "phase_fraction": 0.3}}, "forward"),
        ("bev_mixed", {"rolling_resistance": {"crr_scale": 1.6},
                       "vehicle_mass": {"mass_scale": 1.2}}, "forward"),
        ("bev_mixed", {"regen_limited": {"regen_fraction": 0.5},
                       "aux_constant": {"aux_power_w": 800.0}}, "forward"),
    ]
    for setting, effects, gen in pairs:
        out.append(HonestCase("pair: " + " + ".join(effects), setting, effects, {},
                              tuple(effects), generator=gen, seed=s()))
    # Sensor effects: the current gain (in the library since issue 13, at the place
    # and with the seeds its out-of-library cases had), then the effects outside it.
    for name in ("current_gain", *OUT_OF_LIBRARY):
        if name == "compressor_shutdown":
            continue  # in the failure list above
        for setting in (("fc",) if name == "h2_meter_gain" else ("bev_mixed", "fc")):
            if name == "current_gain":
                out.append(HonestCase("single: current_gain (3 %)", setting,
                                      {name: GAIN_3_PERCENT}, {}, (name,), seed=s()))
                continue
            params = OUT_OF_LIBRARY[name][1]
            out.append(HonestCase(f"outside the library: {name}", setting, {}, {name: params},
                                  _expect_outside(name), seed=s()))
    # Single library effects on the forward truth (motor efficiency: the plant truth).
    for effect, settings in WHERE.items():
        if effect in ("dcdc_bypass", "cold_start", "apu_ramp"):
            continue  # the story, series-only, and the forward model's own lag
        for setting in settings:
            if setting.startswith("phev"):
                continue
            vehicle = load_vehicle(HONEST_SETTINGS[setting][0])
            params = {}
            for p in CANDIDATES[effect].parameters(_ParamContext(vehicle)):
                lo, hi = p.realistic
                params[p.name] = float(rng.uniform(lo, hi))
            gen = "plant" if effect == "motor_efficiency" else "forward"
            amb = float(rng.uniform(-5.0, 10.0)) if effect == "battery_thermal" else \
                float(rng.uniform(5.0, 35.0))
            out.append(HonestCase(f"single: {effect}", setting, {effect: params}, {}, (effect,),
                                  generator=gen, seed=s(), ambient_temp_c=amb))
    for setting in ("fc", "fc_microcab", "bev_city", "bev_mixed"):
        for _ in range(5):
            out.append(HonestCase("clean forward run", setting, {}, {}, (), seed=s(),
                                  ambient_temp_c=float(rng.uniform(-5.0, 35.0))))
    # Candidates added by issue 13 item 4 and road_load_abc on battery vehicles, after
    # the cases above (their seeds unchanged): single cases and look-alike pairs. The
    # coast-down form has the forward truth too since the forward model takes the
    # coast-down road load (issue 13, fourth step; the plant's before).
    for effect, settings, gen in (("charge_resistance", ("bev_city", "bev_mixed"), "forward"),
                                  ("ocv_hysteresis", ("bev_mixed", "fc"), "forward"),
                                  ("road_load_abc", ("bev_mixed", "fc"), "forward")):
        for setting in settings:
            vehicle = load_vehicle(HONEST_SETTINGS[setting][0])
            params = {p.name: float(rng.uniform(*p.realistic))
                      for p in CANDIDATES[effect].parameters(_ParamContext(vehicle))}
            out.append(HonestCase(f"single: {effect}", setting, {effect: params}, {},
                                  (effect,), generator=gen, seed=s(),
                                  ambient_temp_c=float(rng.uniform(5.0, 35.0))))
    bev = load_vehicle("bev")
    ocv, cap = float(np.mean(bev.battery.ocv_v)), bev.battery.capacity_ah
    new_pairs = [
        ("bev_mixed", {"current_gain": {"current_gain": 0.04},
                       "current_offset": {"current_offset_a": 1.0}}, "forward"),
        ("bev_city", {"charge_resistance": {"charge_resistance_scale": 1.8},
                      "battery_resistance": {"r0_scale": 1.5}}, "forward"),
        ("bev_mixed", {"ocv_hysteresis": {"hysteresis_v": 0.004 * ocv,
                                          "hysteresis_charge_ah": 0.02 * cap},
                       "battery_rc": {"r1_ohm": 0.04, "tau_s": 300.0}}, "forward"),
        ("bev_mixed", {"road_load_abc": {"road_force_n": 80.0, "road_force_per_mps2": 0.06},
                       "vehicle_mass": {"mass_scale": 1.2}}, "forward"),
    ]
    for setting, effects, gen in new_pairs:
        out.append(HonestCase("pair: " + " + ".join(effects), setting, effects, {},
                              tuple(effects), generator=gen, seed=s()))
    return out


def _honest_run(case: HonestCase, follow_up: str | None = None):
    """(vehicle, synthetic run) of a case; ``follow_up``: the follow-up run of that name
    (:mod:`ems.diagnosis.experiments`) with the same truth, its own noise seed."""
    from ems.diagnosis.synth import GENERATORS
    name, cycle_name, start, stop, soc0, power = HONEST_SETTINGS[case.setting]
    vehicle = load_vehicle(name)
    cycle = load_cycle(cycle_name)
    cycle = cycle.slice(start, stop if stop is not None else cycle.duration_s)
    seed = case.seed
    if follow_up is not None:
        from ems.diagnosis.experiments import follow_up_cycle
        cycle, _ = follow_up_cycle(follow_up, cycle)
        seed = case.seed + 1 + list(("rest", "steady_speeds")).index(follow_up)
    gen = GENERATORS[case.generator]
    if case.generator == "forward":
        from functools import partial

        from ems.forward import ForwardDynamics
        # The compressor shutdown is an effect the library does not have: on only
        # where a case hides it; every other forward dynamic stays on.
        gen = partial(gen, dynamics=ForwardDynamics(
            compressor_limit="compressor_shutdown" in case.outside))
    if case.outside:
        gen = _outside_wrapper(gen, case.outside, 0.1)
    run = synthesize(vehicle, cycle, case.effects, seed=seed, initial_soc=soc0,
                     apu_power_w=power, ambient_temp_c=case.ambient_temp_c,
                     signals=_signals(vehicle), generator=gen)
    return vehicle, run


def _corrupt(path: Path, how: str, seed: int) -> None:
    if not how:
        return
    lines = path.read_text().splitlines()
    head = [ln for ln in lines if ln.startswith("#")]
    body = [ln for ln in lines if not ln.startswith("#")]
    header, rows = body[0], body[1:]
    if how == "drop_rows":
        rng = np.random.default_rng(seed)
        drop = set(rng.choice(np.arange(30, len(rows) - 30), 60, replace=False).tolist())
        rows = [r for i, r in enumerate(rows) if i not in drop]
    elif how == "kmh":
        col = header.split(",").index("speed_mps")
        new = []
        for r in rows:
            cells = r.split(",")
            cells[col] = f"{float(cells[col]) * 3.6:.3f}"
            new.append(",".join(cells))
        rows = new
    else:
        raise ValueError(how)
    path.write_text("\n".join(head + [header] + rows) + "\n")


def run_honest_case(case: HonestCase, workdir: Path, max_effects: int = 2,
                    follow_up: bool = False) -> dict:
    """Generate, corrupt, read and diagnose one case; score the outcome against ``expect``.

    ``follow_up``: where the run's verdict is ``indistinguishable`` and names the
    follow-up runs that would separate the look-alikes (``diag.separating_runs``),
    drive them on the same truth and diagnose the runs together
    (:class:`ems.diagnosis.calibrate.MultiRunModel`, parameters shared), as a
    calibration engineer would; the row is scored on that answer and keeps the
    single run's as ``single_run_*``.

    ``score``: ``correct`` (the expected effects named, or the expected
    ``unexplained`` / ``agrees`` / ``data_problem`` outcome), ``partial`` (one
    of two hidden effects named, nothing else), ``wrong`` (an
    effect named that the truth does not have), ``undecided`` (the truth among
    indistinguishable explanations, or unexplained where a library effect was
    hidden: honest but not an answer).
    """
    from ems.diagnosis.fitting import diagnose
    vehicle, run = _honest_run(case)
    path = workdir / f"honest_{case.seed}.csv"
    run.write(path)
    _corrupt(path, case.corrupt, case.seed)
    data = read_measured(path)
    model = ReplayModel(vehicle, data)
    t0 = time.perf_counter()
    diag = diagnose(model, max_effects=max_effects)
    single = {"single_run_outcome": diag.outcome, "single_run_named": sorted(diag.named),
              "separating_runs": list(diag.separating_runs), "follow_up_runs": []}
    if follow_up and diag.outcome == "indistinguishable" and diag.separating_runs:
        from ems.diagnosis.calibrate import MultiRunModel
        models = [model]
        for exp in diag.separating_runs:
            _, extra = _honest_run(case, exp)
            p2 = workdir / f"honest_{case.seed}_{exp}.csv"
            extra.write(p2)
            models.append(ReplayModel(vehicle, read_measured(p2)))
            single["follow_up_runs"].append(exp)
        model = MultiRunModel(models)
        diag = diagnose(model, max_effects=max_effects)
    wall = time.perf_counter() - t0
    named = set(diag.named)
    truth = set(case.effects)
    considered = set(n for f in diag.alternatives + diag.partial[-1:] for n in f.names) \
        if diag.outcome == "indistinguishable" else set()
    expect = set(case.expect)
    allowed = set(FORWARD_TRUTH.get(vehicle.kind, ())) if case.generator == "forward" else set()
    score = score_outcome(expect, named, truth, diag.outcome, allowed)
    ok = score == "correct"
    row = {"label": case.label, "setting": case.setting, "generator": case.generator,
           "allowed": sorted(allowed),
           "truth": {**case.effects, **case.outside}, "expect": sorted(expect),
           "outcome": diag.outcome, "named": sorted(named), "score": score,
           "alternatives": [list(f.names) for f in diag.alternatives],
           "partial": [list(f.names) for f in diag.partial[-1:]],
           "considered": sorted(considered),
           "nominal_held_out_cost": diag.nominal.test_cost,
           "final_held_out_cost": (diag.selected[-1].test_cost if diag.selected else
                                   (diag.partial[-1].test_cost if diag.partial else
                                    diag.nominal.test_cost)),
           "verdict": diag.verdict, "wall_s": wall, **single}
    if single["follow_up_runs"]:
        row["single_run_score"] = score_outcome(expect, set(single["single_run_named"]), truth,
                                                single["single_run_outcome"], allowed)
    if ok and case.effects and diag.final is not None:
        fitted = diag.final.values_dict()
        errors = {}
        for name, params in case.effects.items():
            for p in CANDIDATES[name].parameters(model):
                if not p.identifiable or p.name not in params or p.name not in fitted:
                    continue
                if p.name.endswith("_s") and params[p.name] > float(model.data.time_s[-1]) / 2:
                    continue
                true = params[p.name]
                scale = abs(true) if abs(true) > 1e-9 else max(abs(p.upper), abs(p.lower))
                errors[f"{name}.{p.name}"] = abs(fitted[p.name] - true) / scale
        row["parameter_errors"] = errors
    return row


#: Effects the forward-model truth itself has on a vehicle with an APU: its fuel-cell
#: lag (2 s) and start-up (1 s) are a lagging APU, so naming ``apu_ramp`` there is
#: right (not required).
FORWARD_TRUTH = {"fuel_cell": ("apu_ramp",), "series": ("apu_ramp",)}


def score_outcome(expect: set, named: set, truth: set, outcome: str,
                  allowed: set = frozenset()) -> str:
    """The score of one honest-suite answer (see :func:`run_honest_case`).

    ``allowed``: effects the truth has besides the hidden ones (the forward
    model's own APU lag, :data:`FORWARD_TRUTH`); naming them is not wrong.
    """
    from ems.diagnosis.outcome import canonical
    # One physics in two parametrisations (outcome.EQUIVALENT) is one answer.
    named, truth, expect = set(canonical(named)), set(canonical(truth)), set(canonical(expect))
    named = set(named) - set(allowed) if named - set(allowed) else set(named)
    truth = set(truth) | set(allowed)
    if expect == {"unexplained"}:
        ok = outcome == "unexplained"
    elif expect == {"data_problem"}:
        ok = outcome == "data_problem"
    elif not expect:
        ok = outcome == "agrees"
    else:
        ok = outcome == "explained" and named == expect
    if not expect and outcome != "agrees":
        return "false_alarm"
    if ok:
        return "correct"
    if named and named < expect and outcome == "explained":
        return "partial"  # one of two hidden effects named, nothing else
    if named - truth:
        return "wrong"
    if outcome == "agrees" and expect and expect != {"unexplained"}:
        return "missed"
    if outcome in ("unexplained", "indistinguishable", "explained"):
        return "undecided"
    return "missed"


def run_honest_suite(case_list=None, max_effects: int = 2, progress=None,
                     follow_up: bool = False) -> list:
    """Every case of :func:`honest_cases` (default the full set); one row each
    (``follow_up``: see :func:`run_honest_case`)."""
    case_list = honest_cases() if case_list is None else case_list
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        for case in case_list:
            rows.append(run_honest_case(case, Path(tmp), max_effects, follow_up))
            if progress:
                progress(rows[-1])
    return rows


def clopper_pearson(successes: int, n: int, confidence: float = 0.95) -> tuple:
    """Two-sided exact (Clopper-Pearson) confidence interval of a binomial proportion."""
    from scipy.stats import beta
    a = (1 - confidence) / 2
    lo = 0.0 if successes == 0 else float(beta.ppf(a, successes, n - successes + 1))
    hi = 1.0 if successes == n else float(beta.ppf(1 - a, successes + 1, n - successes))
    return lo, hi


def honest_summary(rows) -> dict:
    """The rates of the issue's targets, each with its 95 % Clopper-Pearson interval."""
    effect = [r for r in rows if r["expect"] and r["expect"] != ["data_problem"]]
    clean = [r for r in rows if not r["expect"]]
    errs = [e for r in rows for e in r.get("parameter_errors", {}).values()]

    def rate(k, n):
        lo, hi = clopper_pearson(k, n) if n else (float("nan"), float("nan"))
        return {"count": k, "of": n, "fraction": k / n if n else float("nan"),
                "ci95_low": lo, "ci95_high": hi}
    pairs = [r for r in effect if len(r["expect"]) == 2]
    # Top-1: the first answer is right (for a pair: what is named is all true and not
    # empty; "both_of_pair_named" counts the pairs named in full).
    return {"correct_top1": rate(sum(r["score"] in ("correct", "partial") for r in effect),
                                 len(effect)),
            "exactly_right": rate(sum(r["score"] == "correct" for r in effect), len(effect)),
            "both_of_pair_named": rate(sum(r["score"] == "correct" for r in pairs), len(pairs)),
            "honestly_undecided": rate(sum(r["score"] == "undecided" for r in effect),
                                       len(effect)),
            "wrong_cause_named": rate(sum(r["score"] == "wrong" for r in effect), len(effect)),
            "false_alarm_clean": rate(sum(r["outcome"] != "agrees" for r in clean), len(clean)),
            "parameters_within_10_percent": rate(sum(e <= 0.10 for e in errs), len(errs)),
            "wall_s": float(sum(r["wall_s"] for r in rows))}
