"""Calibration across runs: one vehicle fitted to several measured runs, judged on others.

:class:`MultiRunModel` puts several replay models of the same vehicle side by
side: the physical parameters (the knobs) are shared, each run keeps its own
initial state (its initial SOC and battery temperature, read from its own
file; an engine's warmth starts cold in each run when the warm-up candidate
is fitted). Its residuals are the runs' residuals one after the other, so
:func:`ems.diagnosis.fitting.diagnose` fits, ranks and selects on it exactly
as on one run (its held-out blocks lie within each run, ten per run:
:class:`ems.diagnosis.fitting.Objective` reads :attr:`MultiRunModel.run_slices`).

:func:`validation_rows` judges a calibration on whole runs the fit never
saw: measured, model-as-given and calibrated fuel, fuel-rate RMSE, and the
noise-weighted cost gain per run.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from ems.diagnosis.replay import NOMINAL, Knobs
from ems.errors import EmsInputError


@dataclass(frozen=True, eq=False)
class _CombinedData:
    """The runs' data one after the other (what the fitting and the report read)."""

    runs: list
    source: str
    meta: dict
    time_s: np.ndarray
    speed_mps: np.ndarray
    sample_time_s: float
    resolution: dict = field(default_factory=dict)
    signals: dict = field(default_factory=dict)
    valid: dict = field(default_factory=dict)

    @property
    def n_samples(self) -> int:
        return int(self.time_s.size)

    @property
    def issues(self) -> list:
        """Every run's data issues (a blocking one in any run blocks the calibration)."""
        return [i for d in self.runs for i in getattr(d, "issues", [])]

    def quality_rows(self) -> list:
        rows = []
        for d in self.runs:
            for q in d.quality_rows():
                rows.append({**q, "message": f"{Path(d.source).name}: {q['message']}"})
        return rows


class MultiRunModel:
    """Several replay models of one vehicle, fitted with shared parameters (module docstring)."""

    impose = None
    has_elevation = False
    grade_rad = None

    def __init__(self, models: list):
        if not models:
            raise EmsInputError("no measured run to calibrate on", parameter="--measured")
        names = {m.vehicle.name for m in models}
        if len(names) > 1:
            raise EmsInputError(f"runs of different vehicles ({', '.join(sorted(names))})",
                                parameter="--vehicle")
        self.models = list(models)
        self.vehicle = models[0].vehicle
        common = [n for n in models[0].compared if all(n in m.compared for m in models)]
        if not common:
            raise EmsInputError("the runs share no compared signal", parameter="--measured")
        self.compared = common
        self.targets = {n: np.concatenate([m.targets[n] for m in models]) for n in common}
        self.masks = {n: np.concatenate([m.masks[n] for m in models]) for n in common}
        steps = [m.targets[common[0]].size for m in models]
        self.run_slices = []
        start = 0
        for n in steps:
            self.run_slices.append(slice(start, start + n))
            start += n
        dt = models[0].data.sample_time_s
        t = dt * np.arange(start + 1, dtype=float)
        resolution = {}
        for m in models:
            for k, v in m.data.resolution.items():
                resolution[k] = max(resolution.get(k, 0.0), v)
        sources = ", ".join(Path(m.data.source).name for m in models)
        # One sample per step boundary: the first run's samples, then each later
        # run's from its second (the step that joins two runs is that run's first).
        def joined(arrays):
            return np.concatenate([arrays[0][:1]] + [a[1:] for a in arrays])

        speed = joined([m.data.speed_mps for m in models])
        shared = [n for n in models[0].data.signals if all(n in m.data.signals for m in models)]
        signals = {n: joined([m.data.signals[n] for m in models]) for n in shared}
        valid = {n: joined([m.data.valid[n] for m in models]) for n in shared}
        self.data = _CombinedData([m.data for m in models], sources,
                                  {"cycle": "+".join(m.data.meta.get("cycle", "run")
                                                     for m in models)}, t, speed, dt, resolution,
                                  signals, valid)
        self.ambient_temp_k = float(np.mean([m.ambient_temp_k for m in models]))
        self.initial_soc = getattr(models[0], "initial_soc", float("nan"))

    @property
    def n_evaluations(self) -> int:
        return sum(m.n_evaluations for m in self.models)

    def outputs(self, knobs: Knobs = NOMINAL) -> dict:
        outs = [m.outputs(knobs) for m in self.models]
        return {n: np.concatenate([o[n] for o in outs]) for n in self.compared}


def _fuel_name(model):
    for n in ("fuel_rate_gps", "h2_rate_gps"):
        if n in model.compared:
            return n
    return None


def validation_rows(models: list, knobs: Knobs, *, fitted: bool) -> list[dict]:
    """Per run: measured, as-given and calibrated fuel [g], fuel-rate RMSE [g/s], cost gain.

    Parameters
    ----------
    models : list of replay models
    knobs : Knobs
        The calibration (the selected effects' fitted values).
    fitted : bool
        Whether these runs were fitted (calibration) or never seen (validation).
    """
    rows = []
    for m in models:
        nominal, calibrated = m.outputs(NOMINAL), m.outputs(knobs)
        row = {"run": Path(m.data.source).name, "role": "fitted" if fitted else "validation",
               "samples": int(m.data.n_samples)}
        cost = {}
        for label, out in (("as_given", nominal), ("calibrated", calibrated)):
            sse = 0.0
            for n in m.compared:
                mk = m.masks[n]
                r = (out[n] - m.targets[n])[mk]
                scale = np.std(m.targets[n][mk]) + 1e-12
                sse += float(np.mean((r / scale) ** 2)) if r.size else 0.0
            cost[label] = sse
        row["cost_gain"] = 1.0 - cost["calibrated"] / cost["as_given"] if cost["as_given"] > 0 \
            else 0.0
        fuel = _fuel_name(m)
        if fuel is not None:
            mk = m.masks[fuel]
            dt = np.diff(m.data.time_s)
            meas = float(np.sum((m.targets[fuel] * dt)[mk]))
            row["fuel_measured_g"] = meas
            for label, out in (("as_given", nominal), ("calibrated", calibrated)):
                model_g = float(np.sum((out[fuel] * dt)[mk]))
                row[f"fuel_{label}_g"] = model_g
                row[f"fuel_error_{label}_percent"] = 100.0 * (model_g / meas - 1.0) if meas else None
                r = (out[fuel] - m.targets[fuel])[mk]
                row[f"fuel_rate_rmse_{label}_gps"] = float(np.sqrt(np.mean(r ** 2)))
            row["rmse_ratio"] = row["fuel_rate_rmse_calibrated_gps"] / \
                row["fuel_rate_rmse_as_given_gps"]
        rows.append(row)
    return rows
