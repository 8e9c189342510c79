"""The diagnosis report: Markdown, JSON, plots and the extended vehicle TOML.

Contents: data quality; what the simulation gets wrong (metrics per signal,
measured vs simulated with the residual underneath); the ranking of the
candidates with held-out cost, BIC and AIC; the verdict with the evidence
(held-out gain, BIC difference to the runner-up, fitted parameters with
standard deviations), or the residual correlates when nothing explains the
discrepancy; the metrics before and after on the held-out blocks.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from ems.diagnosis.extend import extended_vehicle_data, write_vehicle_toml
from ems.diagnosis.fitting import Diagnosis, held_out_gain
from ems.diagnosis.metrics import all_metrics, residual_correlates
from ems.diagnosis.replay import NOMINAL

PLOT_SIGNALS = 6


def summarise(diag: Diagnosis) -> dict:
    """Everything the report shows, as JSON-ready data (units in the field names)."""
    model, obj = diag.model, diag.objective
    nominal_out = obj.nominal
    final_out = model.outputs(diag.final_knobs) if diag.final is not None else nominal_out
    ranking = []
    for f in diag.ranking:
        ranking.append({"candidate": f.names[0], "parameters": f.values_dict(),
                        "train_cost": f.train_cost, "held_out_cost": f.test_cost,
                        "held_out_gain": held_out_gain(diag.nominal, f),
                        "delta_bic": diag.nominal.bic - f.bic,
                        "delta_aic": diag.nominal.aic - f.aic, "fit_time_s": f.seconds,
                        "model_evaluations": f.nfev})
    out = {
        "source": model.data.source, "vehicle": model.vehicle.name,
        "samples": model.data.n_samples, "sample_time_s": model.data.sample_time_s,
        "duration_s": float(model.data.time_s[-1]), "imposed": model.impose,
        "compared_signals": model.compared,
        "noise_floor": dict(obj.scale),
        "data_quality": model.data.quality_rows(),
        "nominal": {"held_out_cost": diag.nominal.test_cost, "bic": diag.nominal.bic,
                    "aic": diag.nominal.aic},
        "ranking": ranking,
        "not_applicable": diag.not_applicable,
        "significant": diag.significant, "named": list(diag.named), "verdict": diag.verdict,
        "outcome": diag.outcome,
        "discrepancy": _discrepancy_json(diag.discrepancy),
        "partial_explanation": [_fit_json(diag, f) for f in diag.partial],
        "indistinguishable_from": [_fit_json(diag, f) for f in diag.alternatives],
        "separating_runs": list(getattr(diag, "separating_runs", [])),
        "joint_pair_fits": [_fit_json(diag, f) for f in
                            sorted(diag.pair_fits, key=lambda f: f.test_cost)],
        "thresholds": {"min_held_out_gain": _fitting().MIN_HELD_OUT_GAIN,
                       "min_delta_bic": _fitting().MIN_DELTA_BIC,
                       "parsimony": _fitting().PARSIMONY,
                       "agree_held_out_cost_noise_units": _outcome().AGREE_COST,
                       "lookalike_margin": _outcome().LOOKALIKE_MARGIN},
        "steps": [{"effects": list(f.names), "held_out_cost": f.test_cost, "bic": f.bic}
                  for f in diag.selected],
        "second_effect_trials": [{"effects": list(f.names), "held_out_cost": f.test_cost,
                                  "delta_bic_vs_one_effect": diag.selected[0].bic - f.bic}
                                 for f in diag.second_ranking] if diag.selected else [],
        "runtime_s": diag.seconds,
        "model_evaluations": model.n_evaluations,
    }
    if diag.final is not None:
        f = diag.final
        runner = next((r for r in diag.ranking if r.names[0] not in f.names), None)
        out["winner"] = {
            "effects": list(f.names),
            "parameters": [{"name": p.name, "value": float(v),
                            "std": float(s) if s is not None and np.isfinite(s) else None,
                            "lower": p.lower, "upper": p.upper,
                            "at_bound": bool(np.isclose(v, p.lower, rtol=1e-4, atol=1e-12) or
                                             np.isclose(v, p.upper, rtol=1e-4, atol=1e-12))}
                           for p, v, s in zip(f.parameters, f.values,
                                              f.std if f.std is not None else
                                              [None] * len(f.values))],
            "held_out_gain": held_out_gain(diag.nominal, diag.selected[-1]),
            "runner_up": runner.names[0] if runner else None,
            "delta_bic_to_runner_up": (runner.bic - diag.selected[0].bic) if runner else None,
        }
    out["metrics_held_out"] = {"before": all_metrics(model, nominal_out, obj.test),
                               "after": all_metrics(model, final_out, obj.test)}
    out["metrics_all"] = {"before": all_metrics(model, nominal_out, obj.everything),
                          "after": all_metrics(model, final_out, obj.everything)}
    out["residual_correlates"] = residual_correlates(model, final_out, obj.everything)
    return out


def _fit_json(diag: Diagnosis, f) -> dict:
    """One fit: effects, parameters, held-out cost and gain, dBIC (positive: lower BIC)."""
    return {"effects": list(f.names), "parameters": f.values_dict(),
            "held_out_cost": f.test_cost, "held_out_gain": held_out_gain(diag.nominal, f),
            "delta_bic": diag.nominal.bic - f.bic}


def _discrepancy_json(d: dict) -> dict:
    if not d:
        return {}
    return {"held_out_cost_noise_units": d["held_out_cost"],
            "rms_noise_units": d["rms_noise_units"],
            "signals": [{"signal": r["signal"], "held_out_cost_noise_units": r["held_out_cost"]}
                        for r in d["signals"]],
            "regimes": [{"regime": r["regime"], "rule": r["rule"],
                         "held_out_cost_noise_units": r["held_out_cost"],
                         "share_of_samples": r["share_of_samples"]} for r in d["regimes"]],
            "residual_correlates": d["correlates"]}


def _fitting():
    import ems.diagnosis.fitting as fitting
    return fitting


def _outcome():
    import ems.diagnosis.outcome as outcome
    return outcome


def plot_signals(diag: Diagnosis, names=None):
    """Measured vs simulated (nominal and extended), residuals underneath, per signal.

    Returns the :class:`matplotlib.figure.Figure` (save it with
    :func:`ems.plotting.save_figure`).
    """
    from ems.plotting import new_figure
    model, obj = diag.model, diag.objective
    names = list(names or model.compared)[:PLOT_SIGNALS]
    final_out = model.outputs(diag.final_knobs) if diag.final is not None else None
    t = model.data.time_s[1:]
    fig, axes = new_figure((10, 2.3 * len(names) + 0.8), 2 * len(names), 1, sharex=True,
                           gridspec_kw={"height_ratios": [2, 1] * len(names)})
    held = obj.test
    for i, name in enumerate(names):
        ax, axr = axes[2 * i, 0], axes[2 * i + 1, 0]
        mask = model.masks[name]
        meas = np.where(mask, model.targets[name], np.nan)
        ax.plot(t, meas, lw=0.8, color="k", label="measured")
        ax.plot(t, obj.nominal[name], lw=0.8, color="tab:red", label="model as given")
        res = np.where(mask, obj.nominal[name] - model.targets[name], np.nan)
        axr.plot(t, res, lw=0.6, color="tab:red")
        if final_out is not None:
            ax.plot(t, final_out[name], lw=0.8, color="tab:blue", ls="--",
                    label="extended: " + " + ".join(diag.named))
            axr.plot(t, np.where(mask, final_out[name] - model.targets[name], np.nan), lw=0.6,
                     color="tab:blue")
        unit = _signal_unit(name)
        ax.set_ylabel(f"{name} [{unit}]", fontsize=8)
        axr.set_ylabel(f"residual [{unit}]", fontsize=8)
        axr.axhline(0, color="0.5", lw=0.5)
        # Shade the held-out blocks.
        edges = np.flatnonzero(np.diff(np.concatenate(([0], held.astype(int), [0]))))
        for a, b in zip(edges[::2], edges[1::2]):
            for axis in (ax, axr):
                axis.axvspan(t[a], t[min(b, t.size - 1)], color="0.92", zorder=0)
        if i == 0:
            ax.legend(fontsize=7, loc="upper right")
            ax.set_title(f"{model.vehicle.name}: {diag.verdict} (grey: held-out blocks)",
                         fontsize=9)
    axes[-1, 0].set_xlabel("time [s]")
    return fig


def _signal_unit(name: str) -> str:
    # Compared signals carry their unit as a suffix (battery_voltage_v, fc_power_w, soc).
    for suffix, unit in (("_v", "V"), ("_w", "W"), ("_a", "A"), ("_gps", "g/s"), ("_g", "g"),
                         ("_c", "°C")):
        if name.endswith(suffix):
            return unit
    return "-"


def plot_ranking(diag: Diagnosis):
    """Held-out cost reduction of every candidate effect (named ones in blue); a Figure."""
    from ems.plotting import new_figure
    names = [f.names[0] for f in diag.ranking]
    gains = [100 * held_out_gain(diag.nominal, f) for f in diag.ranking]
    fig, axes = new_figure((7, 0.3 * len(names) + 1.2))
    ax = axes[0, 0]
    ax.barh(names[::-1], gains[::-1], color=["tab:blue" if n in diag.named else "0.6"
                                             for n in names[::-1]])
    ax.axvline(100 * _fitting().MIN_HELD_OUT_GAIN, color="tab:red", lw=0.8, ls="--",
               label="significance threshold")
    ax.set_xlabel("held-out cost reduction [%]")
    ax.legend(fontsize=7)
    return fig


def _fmt(v, spec=".4g"):
    if v is None or (isinstance(v, float) and not np.isfinite(v)):
        return "-"
    return format(v, spec) if isinstance(v, (int, float)) else str(v)


def markdown(summary: dict) -> str:
    s = summary
    lines = [f"# Diagnosis of {Path(s['source']).name}", "",
             f"Vehicle `{s['vehicle']}`, {s['samples']} samples at {s['sample_time_s']:g} s "
             f"({s['duration_s']:.0f} s); imposed input: `{s['imposed']}`; compared: "
             + ", ".join(f"`{n}`" for n in s["compared_signals"]) + ".", "",
             f"**Verdict ({s['outcome']}): {s['verdict']}.**", ""]
    d = s.get("discrepancy") or {}
    if d:
        lines += ["## Size and place of the discrepancy (model as given, held-out blocks)", "",
                  f"Held-out cost {d['held_out_cost_noise_units']:.4g} noise units (1 = sensor "
                  f"noise; within noise: <= {_outcome().AGREE_COST:g}).", "",
                  "| signal | held-out cost [noise units] |", "|---|---|"]
        lines += [f"| {r['signal']} | {r['held_out_cost_noise_units']:.4g} |"
                  for r in d["signals"]]
        lines += ["", "| regime | rule | held-out cost [noise units] | share of samples [%] |",
                  "|---|---|---|---|"]
        lines += [f"| {r['regime']} | {r['rule']} | {r['held_out_cost_noise_units']:.4g} | "
                  f"{100 * r['share_of_samples']:.0f} |" for r in d["regimes"]]
        lines.append("")
    for title, key in (("Partial explanation (not named: it leaves the model outside the "
                        "noise)", "partial_explanation"),
                       ("Explanations these data cannot tell apart", "indistinguishable_from")):
        if s.get(key):
            lines += [f"## {title}", ""]
            lines += [f"- {' + '.join(f['effects'])}: held-out cost {f['held_out_cost']:.4g}, "
                      f"{100 * f['held_out_gain']:.0f} % lower, dBIC {f['delta_bic']:+.1f}"
                      for f in s[key]]
            lines.append("")
    lines += ["## Data quality", ""]
    if s["data_quality"]:
        lines += [f"- {q['kind']} ({q['column'] or 'file'}): {q['message']}"
                  for q in s["data_quality"]]
    else:
        lines.append("No problems found.")
    lines += ["", "## What the simulation gets wrong (held-out blocks, model as given)", "",
              "| signal | RMSE | bias | NRMSE [%] | end-of-cycle error [%] | final SOC error | "
              "steady-state error [%] |", "|---|---|---|---|---|---|---|"]
    for m in s["metrics_held_out"]["before"]:
        lines.append(f"| {m['signal']} | {_fmt(m.get('rmse'))} | {_fmt(m.get('bias'))} | "
                     f"{_fmt(m.get('nrmse_percent'), '.1f')} | "
                     f"{_fmt(m.get('end_of_cycle_error_percent'), '.2f')} | "
                     f"{_fmt(m.get('final_soc_error'))} | "
                     f"{_fmt(m.get('steady_state_error_percent'), '.2f')} |")
    lines += ["", "![signals](signals.png)", "", "## Candidates", "",
              "Fitted on the even time blocks, judged on the odd ones (cost: mean squared "
              "residual in units of each signal's noise floor).", "",
              "| rank | candidate | parameters | held-out cost | held-out gain [%] | dBIC | "
              "dAIC |", "|---|---|---|---|---|---|---|"]
    for i, r in enumerate(s["ranking"], 1):
        params = ", ".join(f"{k} = {v:.4g}" for k, v in r["parameters"].items()) or "-"
        lines.append(f"| {i} | {r['candidate']} | {params} | {r['held_out_cost']:.4g} | "
                     f"{100 * r['held_out_gain']:.1f} | {r['delta_bic']:.1f} | "
                     f"{r['delta_aic']:.1f} |")
    lines += ["", f"Nominal model: held-out cost {s['nominal']['held_out_cost']:.4g}. "
              f"Significant: held-out gain >= {100 * s['thresholds']['min_held_out_gain']:.0f} % "
              f"and BIC lower by >= {s['thresholds']['min_delta_bic']:g} (dBIC = BIC of the "
              "model as given minus the candidate's: positive is better).", ""]
    if s["not_applicable"]:
        lines.append("Not tried: " + "; ".join(f"{k} ({v})" for k, v in
                                               s["not_applicable"].items()) + ".")
    lines += ["", "![ranking](ranking.png)", ""]
    if "winner" in s:
        w = s["winner"]
        lines += ["## Winner", "",
                  f"{' + '.join(w['effects'])}: held-out cost {100 * w['held_out_gain']:.1f} % "
                  f"lower than the model as given; BIC {_fmt(w['delta_bic_to_runner_up'], '.1f')}"
                  f" below the runner-up ({w['runner_up']}).", "",
                  "| parameter | value | std (Jacobian) | bounds |", "|---|---|---|---|"]
        for p in w["parameters"]:
            flag = " (at bound)" if p["at_bound"] else ""
            lines.append(f"| {p['name']} | {p['value']:.5g}{flag} | {_fmt(p['std'])} | "
                         f"[{p['lower']:.4g}, {p['upper']:.4g}] |")
        lines += ["", "The standard deviations assume independent residuals; measured "
                  "residuals are autocorrelated, so read them as lower bounds.", "",
                  "## Gain (held-out blocks)", "",
                  "| signal | RMSE before | RMSE after | end-of-cycle error before [%] | after [%] |",
                  "|---|---|---|---|---|"]
        for b, a in zip(s["metrics_held_out"]["before"], s["metrics_held_out"]["after"]):
            lines.append(f"| {b['signal']} | {_fmt(b.get('rmse'))} | {_fmt(a.get('rmse'))} | "
                         f"{_fmt(b.get('end_of_cycle_error_percent'), '.2f')} | "
                         f"{_fmt(a.get('end_of_cycle_error_percent'), '.2f')} |")
        if s.get("extended_vehicle_toml"):
            lines += ["", f"Extended vehicle: `{s['extended_vehicle_toml']}` "
                      "(`ems simulate --vehicle` accepts it)."]
        for note in s.get("extension_notes", []):
            lines.append(f"- {note}")
    lines += ["", "## What the remaining residual correlates with", "",
              "| signal | regressor (Pearson r) |", "|---|---|"]
    for name, rows in s["residual_correlates"].items():
        lines.append(f"| {name} | " + ", ".join(f"{r['regressor']} ({r['pearson_r']:+.2f})"
                                                for r in rows) + " |")
    lines += ["", f"Runtime {s['runtime_s']:.1f} s, {s['model_evaluations']} model runs."]
    return "\n".join(lines) + "\n"


def write_report(diag: Diagnosis, out_dir, *, vehicle_source=None) -> dict:
    """Write report.md, report.json, signals.png, ranking.png and the extended TOML.

    Parameters
    ----------
    vehicle_source : str, optional
        Preset name or TOML path of the model under diagnosis; needed for
        the extended TOML (without it none is written).

    Returns
    -------
    dict
        The summary (also in report.json) with the written file paths.
    """
    out_dir = Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    s = summarise(diag)
    files = {}
    if diag.final is not None and vehicle_source is not None:
        from ems import presets
        # the diagnosed vehicle (a variant applied); its own variants do not describe the
        # extended vehicle, so they are not carried over
        data = {k: v for k, v in presets.vehicle_data(vehicle_source).items() if k != "variants"}
        name = f"{data['name']}_extended"
        evidence = (f"{' + '.join(diag.named)} fitted to {Path(diag.model.data.source).name}, "
                    f"held-out gain {100 * s['winner']['held_out_gain']:.0f} %")
        ext, notes = extended_vehicle_data(data, diag.model.vehicle, diag.final_knobs,
                                           name=name, evidence=evidence,
                                           ambient_temp_k=diag.model.ambient_temp_k)
        path = write_vehicle_toml(ext, out_dir / f"{name}.toml",
                                  header=f"Written by ems diagnose: {evidence}.")
        files["extended_vehicle_toml"] = str(path)
        s["extended_vehicle_toml"] = path.name
        s["extension_notes"] = notes
        if diag.final_knobs.grade_scale != NOMINAL.grade_scale and \
                diag.model.grade_rad is not None:
            from ems.cycles import DriveCycle, write_csv
            m = diag.model
            cyc = DriveCycle(f"{m.cycle.name}_graded", m.cycle.time_s, m.cycle.speed_mps,
                             grade_rad=m.grade_rad * diag.final_knobs.grade_scale,
                             provenance={"source": f"ems diagnose of {m.data.source}: grade "
                                                   "from the measured elevation"})
            write_csv(cyc, out_dir / "cycle_with_grade.csv")
            files["cycle_with_grade_csv"] = str(out_dir / "cycle_with_grade.csv")
    from ems.plotting import save_figure
    files["signals_png"] = str(save_figure(plot_signals(diag), out_dir / "signals.png"))
    if diag.ranking:
        files["ranking_png"] = str(save_figure(plot_ranking(diag), out_dir / "ranking.png"))
    s["files"] = files
    (out_dir / "report.md").write_text(markdown(s))
    files["report_md"] = str(out_dir / "report.md")
    (out_dir / "report.json").write_text(json.dumps(_jsonable(s), indent=2))
    files["report_json"] = str(out_dir / "report.json")
    return s


def _jsonable(x):
    if isinstance(x, dict):
        return {k: _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, (np.floating, float)):
        return float(x) if np.isfinite(x) else None
    if isinstance(x, np.integer):
        return int(x)
    if isinstance(x, np.bool_):
        return bool(x)
    return x
