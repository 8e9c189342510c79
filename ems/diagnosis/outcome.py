"""The verdict: which of the possible outcomes a diagnosis has, with its evidence.

Outcomes (:data:`OUTCOMES`):

``data_problem``
    The file has a problem no model may explain (speed or the imposed input
    in the wrong unit, :data:`ems.diagnosis.data_checks.BLOCKING`): no
    candidate is fitted or named.
``agrees``
    No candidate is significant and the model as given leaves a held-out
    cost of at most :data:`AGREE_COST` (mean squared residual in units of
    each signal's noise floor; white sensor noise alone gives 1; the
    generators' finer step, the logger's interpolation and the forward
    model's driver and dynamics leave 1.4-4.8 in the honest suite, which set
    this threshold).
``explained``
    A candidate (or pair) is significant (held-out gain and BIC, see
    :func:`ems.diagnosis.fitting.is_significant`) *and* leaves the model
    within noise (held-out cost at most :data:`AGREE_COST`) or removes at
    least :data:`EXPLAINED_SHARE` of the excess cost.
``indistinguishable``
    As ``explained``, but another candidate (or pair) explains the data about
    as well (held-out cost within :data:`LOOKALIKE_MARGIN`): the report names
    both and the measurement that would tell them apart, and the extended
    model is not written.
``unexplained``
    A significant discrepancy (held-out cost above :data:`AGREE_COST`) that
    no candidate removes down to the noise: its size, the signals and
    driving regimes where it sits and what the residual correlates with are
    reported; the best partial candidate is shown, not named.

A wrong cause named with confidence is the failure this guards against: a
candidate that removes 95 % of a discrepancy but leaves 30 noise units is
a look-alike of something the library does not have.
"""

from __future__ import annotations

import numpy as np

OUTCOMES = ("data_problem", "agrees", "explained", "indistinguishable", "unexplained")
#: Largest held-out cost [noise units^2] of a model that agrees with the data.
AGREE_COST = 6.0
#: A fit that removes at least this share of the excess held-out cost (above the
#: noise's 1) explains the discrepancy even when it leaves more than AGREE_COST: over a
#: long run (the 4536 s seed 000 story) the state signals (SOC) integrate small
#: step-size differences, so what is left grows with the duration [-].
EXPLAINED_SHARE = 0.98
#: Two explanations are look-alikes when their held-out costs differ by less than
#: this fraction of the better one's [-].
LOOKALIKE_MARGIN = 0.10
#: ... unless the training fit tells them apart beyond doubt: a BIC difference of more
#: than 10 between fits with as many parameters is "very strong" evidence (Kass and
#: Raftery 1995, J. Am. Stat. Assoc. 90, table in sec. 3.2) [-].
LOOKALIKE_MAX_DELTA_BIC = 10.0
#: Regimes of the speed trace: name -> rule (v [m/s], a [m/s^2]).
REGIME_TEXT = {"standstill": "v < 0.1 m/s", "accelerating": "a > 0.2 m/s^2",
               "braking": "a < -0.2 m/s^2", "cruising_low": "|a| <= 0.2, v <= 15 m/s",
               "cruising_high": "|a| <= 0.2, v > 15 m/s"}
#: What tells two look-alikes apart (unordered pair -> the measurement that would).
SEPARATING = {
    frozenset(("vehicle_mass", "aero_drag")):
        "a run with steady high-speed cruising (drag) and hard accelerations (mass) would",
    frozenset(("vehicle_mass", "rolling_resistance")):
        "a run with steady low-speed cruising (rolling resistance) and hard accelerations "
        "(mass) would",
    frozenset(("rolling_resistance", "aero_drag")):
        "two constant-speed runs (or a coast-down) well apart in speed would",
    frozenset(("vehicle_mass", "motor_efficiency")):
        "regenerative braking (mass raises it, a worse motor lowers it) or the motor's DC "
        "power would",
    frozenset(("current_offset", "aux_constant")):
        "the current at standstill with the auxiliaries off, or aux_power_w, would",
    frozenset(("capacity_fade", "battery_rc")):
        "rest periods (OCV) at two SOCs would",
    frozenset(("battery_resistance", "battery_thermal")): "battery_temp_c would",
    frozenset(("aero_drag", "aux_duty")):
        "aux_power_w, or a cycle with repeated high-speed phases, would",
    frozenset(("regen_limited", "motor_efficiency")):
        "the motor's DC power while motoring (efficiency) against while braking (regen) would",
    frozenset(("current_gain", "current_offset")):
        "a run where the current swings between charge and discharge (a gain turns with the "
        "current's sign, an offset does not), or the SOC drift against the charge moved (a "
        "gain) rather than against time (an offset), would",
    frozenset(("current_gain", "aux_constant")):
        "the battery voltage against the logged current (a sensor error leaves the voltage "
        "where the model has it; a real load lowers it by R0 x its current) would",
    frozenset(("current_gain", "motor_efficiency")):
        "the battery voltage against the logged current (a sensor gain leaves the voltage "
        "where the model has it; a worse motor draws a current that lowers it) would",
    frozenset(("ocv_hysteresis", "battery_rc")):
        "a rest period (an RC branch relaxes with time at rest; the hysteresis holds, it "
        "moves only with the charge moved) would",
    frozenset(("ocv_hysteresis", "ocv_offset")):
        "a charging phase (a charger, the APU, long regeneration): the hysteresis turns "
        "with the direction of the charge moved, an OCV offset keeps its sign",
    frozenset(("ocv_hysteresis", "capacity_fade")):
        "rest voltages at two SOCs reached in the same direction of charge would",
    frozenset(("engine_efficiency", "engine_friction")):
        "fuel against engine power at two loads and engine speeds (a friction torque costs "
        "fuel in proportion to the engine speed at any load, an efficiency scale in "
        "proportion to the power): a run with steady cruising at low and high load would",
    frozenset(("charge_resistance", "battery_resistance")):
        "the voltage against the current while charging and while discharging separately "
        "would",
}
#: The follow-up run (:mod:`ems.diagnosis.experiments`) that separates two look-alikes
#: (unordered pair -> run name); pairs that need another *signal* rather than another
#: run (the motor's DC power, aux_power_w, battery_temp_c) are not here.
SEPARATING_RUN = {
    **{frozenset(p): "steady_speeds" for p in (
        ("vehicle_mass", "aero_drag"), ("vehicle_mass", "rolling_resistance"),
        ("rolling_resistance", "aero_drag"), ("aero_drag", "aux_duty"),
        ("aero_drag", "aux_constant"), ("rolling_resistance", "aux_constant"),
        ("rolling_resistance", "aux_duty"), ("road_load_abc", "aux_constant"),
        ("road_load_abc", "aux_duty"), ("road_load_abc", "vehicle_mass"),
        # Whether the coast-down correction has its C' v^2 part (or only A'): steady
        # high-speed cruising shows it (added after the first seed 2026 / 7 runs).
        ("road_load_abc", "rolling_resistance"), ("road_load_abc", "aero_drag"))},
    **{frozenset(p): "rest" for p in (
        ("capacity_fade", "battery_rc"), ("ocv_hysteresis", "battery_rc"),
        ("ocv_hysteresis", "capacity_fade"), ("ocv_hysteresis", "ocv_offset"),
        ("ocv_hysteresis", "current_offset"), ("current_gain", "current_offset"),
        ("capacity_fade", "ocv_offset"), ("battery_rc", "ocv_offset"))},
}
#: Explanations that are one physics in two parametrisations: not rivals, and the one
#: named is not wrong when the truth has the other. On a flat road the coast-down
#: correction A' + C' v^2 is a rolling-resistance change (m g dc_r = A') plus a drag
#: change (1/2 rho dc_d A_f = C'); where the speeds cannot show one of its two terms
#: (C' v^2 at the AGV's 7.5 m/s) the other alone is what the data say.
EQUIVALENT = {"road_load_abc": frozenset(("rolling_resistance", "aero_drag"))}
#: A more flexible candidate that holds a simpler one as a special case (duty 1 is a
#: constant load; C' = 0 is a rolling-resistance change): when it does only as well, it
#: is not a rival of the simpler one. Any other more flexible candidate that does as
#: well is (an RC branch or a hysteresis against a capacity fade: the same slow
#: voltage drift with charge).
NESTS = {"aux_duty": frozenset(("aux_constant",)),
         "road_load_abc": frozenset(("rolling_resistance", "aero_drag"))}


def canonical(names) -> frozenset:
    """``names`` with every candidate of :data:`EQUIVALENT` written in its other form."""
    out = set()
    for n in names:
        out |= EQUIVALENT.get(n, {n})
    return frozenset(out)


def _not_a_rival(f, best) -> bool:
    """``f`` is more flexible than ``best`` and holds it: more causes (a pair holds its
    halves), or every cause of ``best`` is one of ``f``'s or held by one (:data:`NESTS`)."""
    if len(f.parameters) <= len(best.parameters):
        return False
    if len(f.names) > len(best.names):
        return True  # two causes that do only as well as one are not preferred
    covered = set()
    for n in f.names:
        covered |= {n} | NESTS.get(n, frozenset())
    return set(best.names) <= covered


def regimes(model) -> dict:
    """Masks of the driving regimes over the model's steps (see :data:`REGIME_TEXT`)."""
    t = model.data.time_s
    v = model.data.speed_mps
    vm = 0.5 * (v[1:] + v[:-1])
    a = np.diff(v) / np.maximum(np.diff(t), 1e-9)
    steady = np.abs(a) <= 0.2
    return {"standstill": vm < 0.1, "accelerating": a > 0.2, "braking": a < -0.2,
            "cruising_low": steady & (vm >= 0.1) & (vm <= 15.0),
            "cruising_high": steady & (vm > 15.0)}


def discrepancy(diag, outputs=None) -> dict:
    """Size and place of what the model leaves on the held-out blocks.

    Returns
    -------
    dict
        ``held_out_cost`` (mean squared residual in noise units; 1 = sensor
        noise), ``rms_noise_units`` (its square root), ``signals`` (cost per
        compared signal, largest first), ``regimes`` (cost and share of the
        samples per driving regime), ``correlates`` (per signal, the
        regressors the residual correlates with, Pearson r).
    """
    from ems.diagnosis.metrics import residual_correlates
    obj = diag.objective
    outputs = obj.nominal if outputs is None else outputs
    cost = obj.cost(outputs, obj.test)
    per = obj.per_signal_sse(outputs, obj.test)
    signals = sorted(({"signal": k, "held_out_cost": s / max(n, 1)} for k, (s, n) in
                      per.items()), key=lambda r: -r["held_out_cost"])
    rows = []
    total = max(int(obj.test.sum()), 1)
    for name, mask in regimes(diag.model).items():
        m = obj.test & mask
        if m.sum() < 5:
            continue
        rows.append({"regime": name, "rule": REGIME_TEXT[name],
                     "held_out_cost": obj.cost(outputs, m),
                     "share_of_samples": float(m.sum() / total)})
    rows.sort(key=lambda r: -r["held_out_cost"])
    return {"held_out_cost": cost, "rms_noise_units": float(np.sqrt(max(cost, 0.0))),
            "signals": signals, "regimes": rows,
            "correlates": residual_correlates(diag.model, outputs, obj.everything)}


def lookalikes(diag, best) -> list:
    """Other one- or two-effect fits that explain the data about as well as ``best``."""
    pool = list(diag.ranking) + list(diag.second_ranking) + list(getattr(diag, "pair_fits", []))
    seen, out = {frozenset(best.names)}, []
    for f in sorted(pool, key=lambda f: f.test_cost):
        key = frozenset(f.names)
        if key in seen or canonical(key) == canonical(best.names):
            continue
        seen.add(key)
        # A more flexible explanation that holds the simpler one and does as well is not
        # a rival: the simpler one goes first (a duty-cycled load of duty 1 is a
        # constant load). One that does not hold it is (NESTS).
        if _not_a_rival(f, best):
            continue
        if f.test_cost <= best.test_cost * (1.0 + LOOKALIKE_MARGIN) and \
                f.bic - best.bic <= LOOKALIKE_MAX_DELTA_BIC and \
                f.test_cost <= AGREE_COST and not key < frozenset(best.names) and \
                not key > frozenset(best.names):
            out.append(f)
    return out


def separating_text(a: tuple, b: tuple) -> str:
    """What would tell explanation ``a`` from ``b`` (from :data:`SEPARATING`)."""
    texts = []
    for x in a:
        for y in b:
            t = SEPARATING.get(frozenset((x, y)))
            if t and t not in texts:
                texts.append(t)
    return "; ".join(texts) or "a run that excites them differently would"


def separating_runs(best: tuple, alternatives) -> list:
    """The follow-up runs (:data:`SEPARATING_RUN`) that would tell ``best`` from each rival.

    A member both explanations share needs no separating; of the members that
    differ, every pair with a known run contributes it. Empty when no run is
    known to separate them (another signal is needed).
    """
    runs = []
    for alt in alternatives:
        names = getattr(alt, "names", alt)
        a, b = set(best) - set(names), set(names) - set(best)
        for x in sorted(a):
            for y in sorted(b):
                run = SEPARATING_RUN.get(frozenset((x, y)))
                if run and run not in runs:
                    runs.append(run)
    return runs


def judge(diag) -> None:
    """Set ``diag.outcome``, ``diag.discrepancy``, ``diag.alternatives``, ``diag.partial``
    and ``diag.verdict`` (see the module docstring). A partial or ambiguous
    explanation is moved out of ``diag.selected``: nothing is named then."""
    nominal = diag.nominal
    diag.discrepancy = discrepancy(diag)
    diag.alternatives = []
    diag.partial = []
    diag.separating_runs = []
    size = diag.discrepancy["held_out_cost"]
    if diag.selected:
        best = diag.selected[-1]
        left = best.test_cost
        gain = 100 * (1 - left / nominal.test_cost) if nominal.test_cost > 0 else 0.0
        removed = (nominal.test_cost - left) / max(nominal.test_cost - 1.0, 1e-12)
        if left > AGREE_COST and removed < EXPLAINED_SHARE:
            diag.partial = list(diag.selected)
            diag.selected = []
            diag.final = None
            diag.outcome = "unexplained"
            diag.verdict = (f"significant discrepancy that no candidate explains: held-out cost "
                            f"{size:.3g} noise units ({_where(diag.discrepancy)}); the best, "
                            f"{' + '.join(best.names)}, lowers it by {gain:.0f} % but leaves "
                            f"{left:.3g} (within noise: <= {AGREE_COST:g}, or {100 * removed:.0f} "
                            f"% of the excess removed against {100 * EXPLAINED_SHARE:.0f} %)")
            return
        alts = lookalikes(diag, best)
        if alts:
            diag.alternatives = alts
            diag.partial = list(diag.selected)
            diag.selected = []
            diag.final = None
            diag.outcome = "indistinguishable"
            diag.separating_runs = separating_runs(best.names, alts)
            names = [" + ".join(best.names)] + [" + ".join(f.names) for f in alts]
            diag.verdict = (f"{' or '.join(names)}: these data cannot tell them apart "
                            f"(held-out cost {left:.3g} against "
                            f"{', '.join(f'{f.test_cost:.3g}' for f in alts)}); "
                            f"{separating_text(best.names, alts[0].names)}")
            if diag.separating_runs:
                from ems.diagnosis.experiments import EXPERIMENTS
                diag.verdict += "; follow-up run: " + "; ".join(
                    f"{r} ({EXPERIMENTS[r]})" for r in diag.separating_runs)
            return
        diag.outcome = "explained"
        dbic = nominal.bic - best.bic
        diag.verdict = (f"{' + '.join(best.names)} explains the discrepancy: held-out cost "
                        f"{size:.3g} -> {left:.3g} noise units ({gain:.0f} % lower), BIC lower "
                        f"by {dbic:.1f}")
        return
    best = diag.ranking[0] if diag.ranking else None
    extra = ""
    if best is not None:
        g = 100 * (1 - best.test_cost / nominal.test_cost) if nominal.test_cost > 0 else 0.0
        extra = (f" (best candidate: {best.names[0]}, held-out cost {g:.0f} % lower, BIC lower "
                 f"by {nominal.bic - best.bic:.1f}; not significant)")
    if size <= AGREE_COST:
        diag.outcome = "agrees"
        diag.verdict = (f"the model agrees with the data within noise: held-out cost "
                        f"{size:.3g} noise units (<= {AGREE_COST:g})" + extra)
    else:
        diag.outcome = "unexplained"
        diag.verdict = (f"significant discrepancy that no candidate explains: held-out cost "
                        f"{size:.3g} noise units ({_where(diag.discrepancy)})" + extra)


def _where(d: dict) -> str:
    sig = ", ".join(f"{r['signal']} {r['held_out_cost']:.3g}" for r in d["signals"][:2])
    reg = d["regimes"][0]["regime"] if d["regimes"] else "-"
    return f"mostly {sig}; worst regime {reg}"


def data_problem_verdict(diag, issues) -> None:
    """The verdict of a run with blocking data problems: nothing is fitted or named."""
    diag.outcome = "data_problem"
    diag.discrepancy = discrepancy(diag)
    diag.alternatives, diag.partial = [], []
    diag.verdict = ("data problem, no cause named until it is fixed: " +
                    "; ".join(f"{i.column}: {i.message}" for i in issues))
