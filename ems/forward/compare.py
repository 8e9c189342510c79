"""Quasi-static against forward-dynamic: side by side, and the difference by cause.

``compare_forward`` runs the quasi-static loop and the forward model with
the same vehicle, cycle and supervisor and decomposes the consumption
difference:

* *time resolution*: the *base* run, forward with a perfect driver and
  every dynamic off, at the fine step, minus quasi-static (the plant at
  10 ms instead of 1 s, battery losses of the instantaneous instead of the
  step-mean power);
* one share per dynamic and for the driver: a forward run with only that
  one switched on (the driver: the full run's driver with every dynamic
  off) minus the base run. Each share is a measured difference of two runs,
  so the shares do not sum to the total;
* *interaction*: what the one-at-a-time shares leave of the total (the
  effects are not additive: a shifted latch switching instant, for
  instance, changes every later step). It is a remainder by definition,
  reported for reading, not a check of anything (``is_remainder``).

Consumption is compared raw and SOC-corrected to the quasi-static run's final
SOC (:func:`ems.kpis.soc_correction`: the chemical energy of the SOC
difference at the APU's best efficiency, the one definition bench, sweep and
dp use too), since a threshold supervisor that fires a second later ends at
another SOC.
"""

from __future__ import annotations

from dataclasses import replace


from ems.cycles import DriveCycle, load as load_cycle
from ems.forward.params import DriverParams, ForwardDynamics
from ems.forward.simulate import simulate_forward
from ems.kpis import CONSUMPTION_UNITS, consumption, soc_corrected_consumption
from ems.simulate import resolve_vehicle, simulate

#: Switches that matter per powertrain.
APPLICABLE = {"series": ("genset_ramp", "genset_inertia", "apu_start", "supervisor_preview"),
              "fuel_cell": ("apu_start", "fuel_cell_lag", "compressor_limit",
                            "supervisor_preview"),
              "bev": (), "conventional": ()}


def _row(name, vehicle, res, reference_soc):
    k = res.kpis
    return {"run": name, "consumption": consumption(vehicle, k)[0],
            "consumption_soc_corrected": soc_corrected_consumption(vehicle, k, reference_soc),
            "final_soc": float(k["final_soc"]) if "final_soc" in k else None,
            "apu_on_time_s": float(k["apu_on_time_s"]),
            "apu_starts": int(k["apu_starts"]),
            "speed_error_rms_kmh": float(k.get("speed_error_rms_kmh", 0.0)),
            "speed_error_max_kmh": float(k.get("speed_error_max_kmh", 0.0)),
            "time_outside_band_s": float(k.get("time_outside_band_s", 0.0)),
            "feasible": bool(k["feasible"])}


def compare_forward(vehicle, cycle, strategy=None, *, dt_s=0.01, driver=None, dynamics=None,
                    initial_soc=None, decompose=True, forward_strategy_params=None,
                    progress=None, **strategy_params) -> dict:
    """Quasi-static and forward runs side by side, and the difference by cause.

    Parameters
    ----------
    vehicle, cycle, strategy, initial_soc, **strategy_params
        As :func:`ems.simulate.simulate`.
    dt_s : float
        Fine step of the forward runs [s].
    driver : DriverParams, optional
        Driver of the full forward run (default PI).
    dynamics : ForwardDynamics, optional
        Dynamics of the full forward run (default all on).
    decompose : bool
        Also run the decomposition (one forward run per cause).
    forward_strategy_params : dict, optional
        Different supervisor settings for the forward runs (the seed 003
        forward model used a 95 % threshold against 90 % in its QSS run).
    progress : callable, optional
        ``progress(label, i, n)`` before each of the ``n`` runs (``ems
        compare-forward`` prints it: the forward runs take seconds each).

    Returns
    -------
    dict
        ``unit``; ``runs``: rows for ``qss`` and ``forward`` (consumption,
        SOC-corrected consumption, final SOC, APU on-time and starts, speed
        error); ``difference_percent``; with ``decompose``, ``shares``: rows
        (cause, delta consumption, delta SOC-corrected, ``is_remainder``): each
        dynamic alone against the base run, and the interaction, the remainder
        that makes them add up to the total.
    """
    vehicle = resolve_vehicle(vehicle)
    cycle = cycle if isinstance(cycle, DriveCycle) else load_cycle(cycle)
    driver = DriverParams() if driver is None else driver
    dynamics = ForwardDynamics() if dynamics is None else dynamics
    fparams = dict(strategy_params, **(forward_strategy_params or {}))
    # The dynamics switched on one at a time (those not already at their quasi-static value).
    switches = [s for s in APPLICABLE[vehicle.kind]
                if getattr(dynamics, s) != (s == "supervisor_preview")]
    n_runs = 2 + (1 + (not driver.perfect) + len(switches) if decompose else 0)
    started = []

    def step(label):
        if progress is not None:
            progress(label, len(started), n_runs)
        started.append(label)
    step("quasi-static")
    qss = simulate(vehicle, cycle, strategy, initial_soc=initial_soc, **strategy_params)
    soc_ref = float(qss.kpis.get("final_soc", float("nan")))

    def forward(drv, dyn, label="forward"):
        step(label)
        return simulate_forward(vehicle, cycle, strategy, dt_s=dt_s, driver=drv, dynamics=dyn,
                                initial_soc=initial_soc, store_fine=False, **fparams).result

    full = forward(driver, dynamics)
    rows = [_row("qss", vehicle, qss, soc_ref),
            _row("forward", vehicle, full, soc_ref)]
    out = {"vehicle": vehicle.name, "cycle": cycle.name, "strategy": qss.strategy,
           "unit": CONSUMPTION_UNITS[vehicle.fuel], "dt_s": dt_s, "runs": rows}
    q, f = rows[0], rows[1]
    out["difference_percent"] = _percent(f["consumption"], q["consumption"])
    out["difference_soc_corrected_percent"] = _percent(f["consumption_soc_corrected"],
                                                       q["consumption_soc_corrected"])
    if not decompose:
        return out
    shares = []

    def share(name, other):
        return _row(name, vehicle, other, soc_ref)

    off = ForwardDynamics.off()
    base = share("time resolution", forward(DriverParams(perfect=True), off, "time resolution"))
    shares.append(_delta("time resolution", base, q))
    if not driver.perfect:
        shares.append(_delta("driver", share("driver", forward(driver, off, "driver")), base))
    for switch in switches:
        # This dynamic alone on top of the base run (the preview: switched off alone).
        alone = replace(off, **{switch: getattr(dynamics, switch)})
        label = "no look-ahead" if switch == "supervisor_preview" else switch.replace("_", " ")
        shares.append(_delta(label, share(label, forward(DriverParams(perfect=True), alone,
                                                         label)), base))
    named = sum(s["delta"] for s in shares)
    named_c = sum(s["delta_soc_corrected"] for s in shares)
    total = f["consumption"] - q["consumption"]
    total_c = f["consumption_soc_corrected"] - q["consumption_soc_corrected"]
    for s in shares:
        s["is_remainder"] = False
    shares.append({"cause": "interaction", "delta": total - named,
                   "delta_soc_corrected": total_c - named_c, "is_remainder": True})
    for s in shares:
        s["share_of_qss_percent"] = 100.0 * s["delta"] / q["consumption"] \
            if q["consumption"] else float("nan")
        s["share_soc_corrected_percent"] = 100.0 * s["delta_soc_corrected"] / \
            q["consumption_soc_corrected"] if q["consumption_soc_corrected"] else float("nan")
    out["shares"] = shares
    return out


def _delta(cause, a, b):
    return {"cause": cause, "delta": a["consumption"] - b["consumption"],
            "delta_soc_corrected": a["consumption_soc_corrected"]
            - b["consumption_soc_corrected"]}


def _percent(a, b):
    return 100.0 * (a - b) / b if b else float("nan")


def decompose(vehicle, cycle, strategy=None, **kwargs):
    """The shares of :func:`compare_forward` only."""
    return compare_forward(vehicle, cycle, strategy, **kwargs)["shares"]


#: Seed 003 sec. 6.6: their forward model against their QSS run, NEDC.
SEED003_FORWARD_L_PER_100KM = 2.531
SEED003_QSS_L_PER_100KM = 1.770


def seed003_comparison(dt_s=0.01, cycle="NEDC") -> dict:
    """The seed 003 sec. 6.6 set-up: QSS latch at 90 %, forward latch at 95 % of the initial charge.

    Both with the seed's ramp (5 rad/s per second to 480 rad/s). Returns the
    QSS runs at 90 % and 95 % (so the threshold change is separated from the
    dynamics) and the decomposition of forward(95 %) against QSS(95 %).
    """
    vehicle = resolve_vehicle("series_phev")
    cycle = load_cycle(cycle) if not isinstance(cycle, DriveCycle) else cycle
    q90 = simulate(vehicle, cycle, "thermostatic", threshold_fraction=0.90)
    ref = float(q90.kpis["final_soc"])
    comp = compare_forward(vehicle, cycle, "thermostatic", dt_s=dt_s, threshold_fraction=0.95)
    q95 = comp["runs"][0]
    r90 = _row("qss 90 %", vehicle, q90, ref)
    fwd = comp["runs"][1]
    return {"qss_90": r90, "qss_95": q95, "forward_95": fwd, "shares": comp["shares"],
            "threshold_share_percent": _percent(q95["consumption"], r90["consumption"]),
            "dynamics_share_percent": _percent(fwd["consumption"], q95["consumption"]),
            "total_percent": _percent(fwd["consumption"], r90["consumption"]),
            "published_percent": _percent(SEED003_FORWARD_L_PER_100KM, SEED003_QSS_L_PER_100KM)}


__all__ = ["compare_forward", "decompose", "seed003_comparison"]
