"""Hidden effects: synthetic runs hide one effect, the diagnosis must find it (issue 7).

The generator (``ems.diagnosis.synth``) is a higher-fidelity run than the
replay under diagnosis: a 0.1 s step with the effect's own dynamics, a
driver who smooths the trace, sensor noise, quantisation and sample-time
jitter, a 1 s log. The diagnosis is not told which effect is present (every
applicable candidate is fitted); the parameters are drawn at random (fixed
seeds) from each candidate's realistic range, on two vehicle/cycle settings
per effect where the effect applies (``ems.diagnosis.suite.WHERE``), and 20
runs hide nothing.

Requirements (issue 7) and why these tolerances: the hidden effect ranked
first (and named significant) in >= 90 % of the cases; "no significant
cause" in >= 95 % of the clean runs. Rates are claimed as rates: the
one-sided 95 % Clopper-Pearson lower bound of the observed fraction must
reach the stated rate, so the clean runs are 60 (15 per setting: even 60 of
60 supports only 95.1 %; the 20 of the first version supported 86 %), and
the 35 hidden-effect cases support 90 % only if all are found (91.8 %); the held-out error at least halved; the
identifiable parameters within 15 % (identifiable: not flagged otherwise in
the candidate library, e.g. a duty cycle's phase, and, for a time constant or
period, at most half the log; the others are reported, and must stay few; an
RC branch with a longer time constant is checked on C1 = tau / R1, which is
what such a log determines). The measured rates and the confusion matrix
are recorded in docs/diagnosis.md.
"""

import numpy as np
import pytest

from ems.diagnosis.suite import cases, confusion, run_suite, summary



@pytest.fixture(scope="module")
def rows():
    # 15 clean runs per setting; the hidden-effect cases are drawn first, so they
    # are the same as with the default 5.
    return run_suite(cases(n_clean_each=15))


def clopper_pearson_lower(successes: int, n: int, confidence: float = 0.95) -> float:
    """One-sided lower confidence bound of a binomial proportion (exact, Clopper-Pearson)."""
    from scipy.stats import beta
    return 0.0 if successes == 0 else float(beta.ppf(1 - confidence, successes,
                                                     n - successes + 1))


def test_clopper_pearson_bound():
    # Textbook values: 20/20 supports 86.1 %, 59/59 is the least n all-success for 95 %.
    assert clopper_pearson_lower(20, 20) == pytest.approx(0.05 ** (1 / 20))
    assert clopper_pearson_lower(20, 20) == pytest.approx(0.861, abs=1e-3)
    assert clopper_pearson_lower(58, 58) < 0.95 <= clopper_pearson_lower(59, 59)


def test_hidden_effect_ranked_first_in_90_percent(rows):
    s = summary(rows)
    assert s["hidden_cases"] >= 2 * 17
    found = round(s["named_first_fraction"] * s["hidden_cases"])
    assert clopper_pearson_lower(found, s["hidden_cases"]) >= 0.90, confusion(rows)


def test_clean_runs_give_no_significant_cause_in_95_percent(rows):
    s = summary(rows)
    assert s["clean_cases"] >= 59
    quiet = round(s["clean_no_cause_fraction"] * s["clean_cases"])
    assert clopper_pearson_lower(quiet, s["clean_cases"]) >= 0.95, \
        [r["named"] for r in rows if r["hidden"] == "none"]


def test_identifiable_parameters_within_15_percent(rows):
    errors = [(r["hidden"], name, e) for r in rows for name, e in
              r.get("parameter_errors", {}).items()]
    assert len(errors) >= 25
    bad = [e for e in errors if e[2] > 0.15]
    assert not bad


def test_weakly_identified_parameters_are_few(rows):
    """Time constants longer than half the log are reported, not checked; they must
    stay the exception."""
    weak = [name for r in rows for name in r.get("weakly_identified_errors", {})]
    checked = [name for r in rows for name in r.get("parameter_errors", {})]
    assert len(weak) <= 0.15 * (len(weak) + len(checked))


def test_held_out_error_at_least_halved(rows):
    """The explainable part of the held-out error (nominal minus what the true model
    leaves: sensor noise and the generator's finer step) is at least halved in every
    case, and the plain held-out error in at least 90 % of them; where noise dominates
    the nominal error no model can halve the plain error (docs/diagnosis.md)."""
    found = [r for r in rows if r["hidden"] != "none" and r["named"] == r["hidden"]]
    explained = np.array([r["explained_fraction"] for r in found])
    assert np.all(explained >= 0.5), [(r["hidden"], r["setting"], r["explained_fraction"])
                                      for r in found if r["explained_fraction"] < 0.5]
    gains = np.array([r["held_out_gain"] for r in found])
    assert np.mean(gains >= 0.5) >= 0.9


def test_seed000_converter_bypass_is_named(rows):
    """Seed 000 sec. 4: AGV at fixed fuel-cell power, battery voltage and charge power
    measured; the step-up converter stops converting in the second half of the run."""
    story = [r for r in rows if r["hidden"] == "dcdc_bypass"]
    assert story and all(r["named"] == "dcdc_bypass" for r in story)
