"""Fitting the candidates, ranking them on held-out data, greedy selection of a second effect.

Residuals of every compared signal are weighted by that signal's noise
floor (estimated once, from the second differences of the nominal model's
residual, which removes the slow model error and keeps the white sensor
noise), so volts, amperes and SOC share one dimensionless cost.

Blocked cross-validation in time: the run is cut into ``n_blocks`` (10)
contiguous blocks, short enough that every driving regime of a standard
cycle falls into both sets; parameters are fitted on the even blocks (the whole run
is simulated, only those samples enter the cost) and judged on the odd
ones, which the fit never saw. The winner is the candidate with the lowest
held-out cost; it is *significant* when it lowers the held-out cost by at
least :data:`MIN_HELD_OUT_GAIN` and its BIC (Gaussian likelihood of the
weighted residuals, on the fitting blocks) by at least :data:`MIN_DELTA_BIC`. A second effect is added the same way on top of the
first (greedy forward selection: every other candidate is fitted on top of
the selected effects, the best three of that conditional ranking are refitted
jointly with them) and kept only when it passes the same test against the
one-effect model.

The winner is refitted on all samples; parameter standard deviations come
from the Jacobian of that fit, cov = s^2 (J^T J)^-1. Residuals are
autocorrelated, so these are lower bounds of the true uncertainty.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, field, replace

import numpy as np
from scipy.optimize import least_squares

from ems.diagnosis.candidates import CANDIDATES, Candidate
from ems.diagnosis.replay import NOMINAL, Knobs, ReplayModel
# Candidates' start values read it too: it lives below both; importable here.
from ems.diagnosis.residual import power_residual  # noqa: F401

MIN_HELD_OUT_GAIN = 0.20
MIN_DELTA_BIC = 10.0
#: Largest residual [noise units] the likelihood of the BIC counts (see Objective.information).
BIC_CLIP = 30.0
PARSIMONY = 0.03
#: Joint fits tried per greedy step (the best of the conditional ranking).
SECOND_EFFECT_TRIALS = 3
#: Mean speed of a step below which the vehicle stands [m/s].
STANDSTILL_MPS = 0.1
#: A standstill longer than this is a rest, left out of the noise floor [s] (the
#: standard cycles' stops are shorter: 68 s at most in WLTC class 3b, 252 s in the AGV
#: cycle; a follow-up run's rests last 1200 s).
REST_MIN_S = 300.0
#: Fewest samples the noise floor is estimated on outside rests (else on every sample) [-].
MIN_FLOOR_SAMPLES = 30


def long_rests(time_s, speed_mps) -> np.ndarray:
    """Per step: part of a standstill (mean speed below :data:`STANDSTILL_MPS`) that lasts
    longer than :data:`REST_MIN_S`."""
    t = np.asarray(time_s, float)
    v = np.asarray(speed_mps, float)
    still = 0.5 * (v[1:] + v[:-1]) < STANDSTILL_MPS
    out = np.zeros(still.size, bool)
    k = 0
    while k < still.size:
        if not still[k]:
            k += 1
            continue
        j = k
        while j < still.size and still[j]:
            j += 1
        if t[j] - t[k] > REST_MIN_S:
            out[k:j] = True
        k = j
    return out


@dataclass
class Fit:
    """A fitted candidate (or set of candidates).

    Attributes
    ----------
    names : tuple of str
    parameters : tuple of Parameter
    values : ndarray
        Fitted parameter values (their units in the names).
    std : ndarray or None
        Standard deviations from the Jacobian (full-data refit only).
    train_cost, test_cost : float
        Weighted mean squared residual on the fitting and the held-out blocks [-].
    bic, aic : float
        On the fitting blocks.
    knobs : Knobs
    nfev : int
        Model evaluations.
    """

    names: tuple
    parameters: tuple
    values: np.ndarray
    train_cost: float
    test_cost: float
    bic: float
    aic: float
    knobs: Knobs
    nfev: int = 0
    std: np.ndarray | None = None
    seconds: float = 0.0

    def values_dict(self) -> dict:
        return {p.name: float(v) for p, v in zip(self.parameters, self.values)}


class Objective:
    """Weighted residuals of a replay model against its measurement, by sample set."""

    def __init__(self, model: ReplayModel, n_blocks: int = 10):
        self.model = model
        n = model.data.n_samples - 1
        block = np.minimum((np.arange(n) * n_blocks) // n, n_blocks - 1)
        # Several runs (ems.diagnosis.calibrate.MultiRunModel): blocks within each run,
        # so that every run is fitted and judged over all of its regimes, and each
        # run's start (a fuel cell starting from zero) falls into a fitting block.
        for sl in getattr(model, "run_slices", ()):
            m = sl.stop - sl.start
            block[sl] = np.minimum((np.arange(m) * n_blocks) // max(m, 1), n_blocks - 1)
        self.train = (block % 2) == 0
        self.test = ~self.train
        self.everything = np.ones(n, bool)
        self.nominal = model.outputs(NOMINAL)
        model._nominal_cache = self.nominal
        self.scale = {}
        # The floor is estimated outside long rests: while driving (and in a cycle's
        # short stops) the replay's step error adds to the sensor noise, in a rest of
        # minutes the noise is the sensor's alone. A run with long rests (a follow-up
        # run, ems.diagnosis.experiments) would otherwise take the quiet rests for the
        # floor and the driving step error for a discrepancy.
        moving = ~long_rests(model.data.time_s, model.data.speed_mps)
        for name in model.compared:
            mk = model.masks[name]
            r = (self.nominal[name] - model.targets[name])[mk]
            d2 = np.diff(r, 2) if r.size > 3 else r
            if r.size > 3:
                centre = moving[mk][1:-1]
                if centre.sum() >= MIN_FLOOR_SAMPLES:
                    d2 = d2[centre]
            sigma = 1.4826 * np.median(np.abs(d2 - np.median(d2))) / np.sqrt(6.0)
            floor = 1e-6 * (np.std(model.targets[name][model.masks[name]]) + 1e-9)
            # Below the logged resolution a residual is quantisation, not information.
            quantum = model.data.resolution.get(name, 0.0) / np.sqrt(12.0)
            self.scale[name] = max(float(sigma), floor, quantum)

    def residuals(self, outputs: dict, samples: np.ndarray) -> np.ndarray:
        parts = []
        for name in self.model.compared:
            m = self.model.masks[name] & samples
            parts.append((outputs[name][m] - self.model.targets[name][m]) / self.scale[name])
        return np.concatenate(parts)

    def per_signal_sse(self, outputs: dict, samples: np.ndarray) -> dict:
        out = {}
        for name in self.model.compared:
            m = self.model.masks[name] & samples
            r = (outputs[name][m] - self.model.targets[name][m]) / self.scale[name]
            out[name] = (float(r @ r), int(m.sum()))
        return out

    def cost(self, outputs: dict, samples: np.ndarray) -> float:
        r = self.residuals(outputs, samples)
        return float(r @ r) / max(r.size, 1)

    def information(self, outputs: dict, samples: np.ndarray, k: int):
        """BIC and AIC of the weighted residuals (one variance in noise-floor units).

        The same weighting as the fit, so that a fit that lowers its cost lowers
        the likelihood term too (profiling one variance per signal instead can
        reward shifting error from a noisy signal to a quiet one).
        """
        # Residuals beyond BIC_CLIP noise units count as BIC_CLIP: a few samples of a
        # transient no small effect describes (a fuel cell starting from zero at the
        # first sample) would otherwise make up most of the likelihood, and a fit that
        # removes 90 % of the held-out error would not lower the BIC (issue 13).
        r = np.clip(self.residuals(outputs, samples), -BIC_CLIP, BIC_CLIP)
        n = max(r.size, 1)
        minus2ll = n * np.log(max(float(r @ r) / n, 1e-300))
        return minus2ll + k * np.log(n), minus2ll + 2 * k


def _fit_one(objective: Objective, names, params, knob_fn, base: Knobs, starts, samples,
             max_nfev=60):
    lo = np.array([p.lower for p in params])
    hi = np.array([p.upper for p in params])
    span = hi - lo
    model = objective.model

    def knobs_at(z):
        return knob_fn(lo + z * span, base)

    def fun(z):
        return objective.residuals(model.outputs(knobs_at(z)), samples)

    best = None
    nfev = 0
    for x0 in starts:
        z0 = np.clip((np.asarray(x0, float) - lo) / span, 1e-6, 1 - 1e-6)
        sol = least_squares(fun, z0, bounds=(0.0, 1.0), diff_step=2e-3, x_scale=1.0,
                            max_nfev=max_nfev, method="trf")
        nfev += sol.nfev * (1 + len(params))
        if best is None or sol.cost < best.cost:
            best = sol
    return lo + best.x * span, best, nfev, lo, span


def _make_knob_fn(candidates: list[Candidate], param_lists):
    def knob_fn(x, base):
        knobs = base
        i = 0
        for cand, params in zip(candidates, param_lists):
            values = {p.name: float(x[i + j]) for j, p in enumerate(params)}
            i += len(params)
            knobs = replace(knobs, **cand.knobs(values))
        return knobs
    return knob_fn


def fit_candidates(objective: Objective, candidates: list[Candidate], base: Knobs = NOMINAL,
                   base_values=None, samples=None, max_nfev=60, single_start=False) -> Fit:
    """Fit ``candidates`` jointly on ``samples`` (default the training blocks) on top of ``base``."""
    t0 = time.perf_counter()
    model = objective.model
    samples = objective.train if samples is None else samples
    param_lists = [c.parameters(model) for c in candidates]
    params = tuple(p for ps in param_lists for p in ps)
    knob_fn = _make_knob_fn(candidates, param_lists)
    names = tuple(c.name for c in candidates)
    if not params:
        knobs = knob_fn(np.array([]), base)
        values, nfev = np.array([]), 1
    else:
        # Start points: every combination of each candidate's own starts
        # (the earlier candidates of a greedy step start at their fitted values).
        per = []
        for c, ps in zip(candidates, param_lists):
            if base_values is not None and c.name in base_values:
                per.append([np.asarray(base_values[c.name], float)])
            else:
                per.append(c.start_points(model, ps))
        starts = [np.concatenate(combo) for combo in _product(per)]
        if single_start:
            starts = starts[:1]
        values, _, nfev, _, _ = _fit_one(objective, names, params, knob_fn, base, starts,
                                         samples, max_nfev)
        knobs = knob_fn(values, base)
    out = model.outputs(knobs)
    k = len(params)
    bic, aic = objective.information(out, objective.train, k)
    return Fit(names, params, values, objective.cost(out, objective.train),
               objective.cost(out, objective.test), bic, aic, knobs, nfev,
               seconds=time.perf_counter() - t0)


def _product(lists):
    out = [[]]
    for options in lists:
        out = [o + [x] for o in out for x in options]
    return out


def refit_all(objective: Objective, fit: Fit, base: Knobs = NOMINAL, max_nfev=40) -> Fit:
    """Refit ``fit``'s candidates on all samples from its values; add the Jacobian uncertainty."""
    model = objective.model
    cands = [CANDIDATES[n] for n in fit.names]
    param_lists = [c.parameters(model) for c in cands]
    if not fit.parameters:
        fit.std = np.array([])
        return fit
    knob_fn = _make_knob_fn(cands, param_lists)
    values, sol, nfev, lo, span = _fit_one(objective, fit.names, fit.parameters, knob_fn, base,
                                           [fit.values], objective.everything, max_nfev)
    m, k = sol.fun.size, len(fit.parameters)
    s2 = 2 * sol.cost / max(m - k, 1)
    jac = sol.jac
    try:
        cov_z = s2 * np.linalg.pinv(jac.T @ jac)
        std = np.sqrt(np.clip(np.diag(cov_z), 0, None)) * span
    except np.linalg.LinAlgError:
        std = np.full(k, np.nan)
    # At a bound the Gaussian uncertainty means little: report it anyway, flagged by the caller.
    new = replace(fit, values=values, knobs=knob_fn(values, base), std=std,
                  nfev=fit.nfev + nfev)
    return new


@dataclass
class Diagnosis:
    """Outcome of :func:`diagnose`.

    Attributes
    ----------
    nominal : Fit
        The model as given (no parameters).
    ranking : list of Fit
        One-effect fits, best held-out cost first.
    not_applicable : dict
        Candidate -> why it was not tried.
    selected : list of Fit
        The significant steps of the greedy selection (0, 1 or 2); the last
        one holds all selected effects, refitted on all samples.
    second_ranking : list of Fit
        Two-effect fits tried on top of the winner.
    significant : bool
    verdict : str
    """

    model: ReplayModel
    objective: Objective
    nominal: Fit
    ranking: list
    not_applicable: dict
    selected: list = field(default_factory=list)
    second_ranking: list = field(default_factory=list)
    final: Fit | None = None
    seconds: float = 0.0
    verdict: str = ""
    #: One of :data:`ems.diagnosis.outcome.OUTCOMES` (set by :func:`ems.diagnosis.outcome.judge`).
    outcome: str = ""
    #: Size and place of the discrepancy of the model as given (``outcome.discrepancy``).
    discrepancy: dict = field(default_factory=dict)
    #: Fits that explain the data about as well as the best (outcome ``indistinguishable``).
    alternatives: list = field(default_factory=list)
    #: A significant fit that does not bring the model within noise, or ambiguous: not named.
    partial: list = field(default_factory=list)
    #: Every pair of the leading candidates fitted jointly (:func:`joint_pairs`).
    pair_fits: list = field(default_factory=list)
    #: Follow-up runs that would separate the look-alikes (outcome ``indistinguishable``;
    #: names of :data:`ems.diagnosis.experiments.EXPERIMENTS`).
    separating_runs: list = field(default_factory=list)

    @property
    def significant(self) -> bool:
        return bool(self.selected)

    @property
    def named(self) -> tuple:
        """The effects named (empty: no significant cause)."""
        return self.selected[-1].names if self.selected else ()

    @property
    def final_knobs(self) -> Knobs:
        return self.final.knobs if self.final is not None else NOMINAL

    @property
    def calibration(self):
        """The fit a calibration applies: the named one, else the best partial or ambiguous
        one (outcome ``unexplained`` or ``indistinguishable``: it lowers the held-out cost
        significantly but is not named as the cause), else None."""
        if self.final is not None:
            return self.final
        return self.partial[-1] if self.partial else None

    @property
    def calibrated_knobs(self) -> Knobs:
        """Knobs of :attr:`calibration` (the model as given when there is none)."""
        fit = self.calibration
        return fit.knobs if fit is not None else NOMINAL


def held_out_gain(reference: Fit, candidate: Fit) -> float:
    """Relative reduction of the held-out cost [-]."""
    return 1.0 - candidate.test_cost / reference.test_cost if reference.test_cost > 0 else 0.0


def is_significant(reference: Fit, candidate: Fit) -> bool:
    return (held_out_gain(reference, candidate) >= MIN_HELD_OUT_GAIN
            and reference.bic - candidate.bic >= MIN_DELTA_BIC)


def parsimonious_order(fits: list) -> list:
    """Fits by held-out cost, except that a simpler fit within :data:`PARSIMONY` of the best goes first.

    A flexible candidate can mimic a simpler one (a duty cycle of duty 1 is a
    constant load) and then wins on held-out cost by a hair; the simpler
    explanation is preferred unless the flexible one is clearly better.
    """
    fits = sorted(fits, key=lambda f: f.test_cost)
    if len(fits) < 2:
        return fits
    best = fits[0]
    close = [f for f in fits if f.test_cost <= best.test_cost * (1 + PARSIMONY)
             and len(f.parameters) < len(best.parameters)]
    if close:
        first = min(close, key=lambda f: (len(f.parameters), f.test_cost))
        fits.remove(first)
        fits.insert(0, first)
    return fits


def diagnose(model: ReplayModel, *, candidates=None, max_effects: int = 2, n_blocks: int = 10,
             max_nfev: int = 60, single_start: bool = False, progress=None) -> Diagnosis:
    """Fit every applicable candidate, rank on held-out blocks, select up to ``max_effects``.

    ``progress(name, i, n)``, if given, is called before each of the ``n``
    candidates' fits (``ems diagnose`` prints it); ``name`` is None once the
    single fits are done (the second-effect search follows).
    """
    import ems.diagnosis.outcome as outcome
    from ems.diagnosis.data_checks import blocking_issues
    t0 = time.perf_counter()
    objective = Objective(model, n_blocks)
    names = list(CANDIDATES) if candidates is None else list(candidates)
    nominal = fit_candidates(objective, [])
    nominal.names = ()
    blocking = blocking_issues(model.data)
    if blocking:  # found before any fit: no physical cause for a file that is wrong
        diag = Diagnosis(model, objective, nominal, [], {n: "data problem" for n in names})
        outcome.data_problem_verdict(diag, blocking)
        diag.seconds = time.perf_counter() - t0
        return diag
    ranking, skipped = [], {}
    for i, name in enumerate(names):
        if progress is not None:
            progress(name, i, len(names))
        cand = CANDIDATES[name]
        why = cand.applies(model)
        if why:
            skipped[name] = why
            continue
        ranking.append(fit_candidates(objective, [cand], max_nfev=max_nfev,
                                      single_start=single_start))
    if progress is not None:
        progress(None, len(names), len(names))
    ranking = parsimonious_order(ranking)
    diag = Diagnosis(model, objective, nominal, ranking, skipped)
    if ranking and is_significant(nominal, ranking[0]):
        diag.selected.append(ranking[0])
        current = ranking[0]
        while len(current.names) < max_effects:
            base_values = {}
            i = 0
            for n in current.names:
                k = len(CANDIDATES[n].parameters(model))
                base_values[n] = current.values[i:i + k]
                i += k
            # Conditional ranking: every other candidate fitted alone on top of the
            # selected effects (held at their values). A second effect masked by a
            # larger first one shows up here, not in the one-effect ranking.
            conditional = []
            for f in ranking:
                if f.names[0] in current.names:
                    continue
                # One start and few iterations: this only ranks.
                cond = fit_candidates(objective, [CANDIDATES[f.names[0]]], base=current.knobs,
                                      max_nfev=15, single_start=True)
                conditional.append((cond.test_cost, f.names[0], cond.values))
            conditional.sort(key=lambda c: c[0])
            trials = []
            # Joint fits (all parameters free) for the most promising few only:
            # they cost most of the time.
            for _, name, values in conditional[:SECOND_EFFECT_TRIALS]:
                cands = [CANDIDATES[n] for n in current.names + (name,)]
                bv = dict(base_values)
                bv[name] = values
                trials.append(fit_candidates(objective, cands, base_values=bv,
                                             max_nfev=max_nfev, single_start=single_start))
            trials.sort(key=lambda f: f.test_cost)
            diag.second_ranking.extend(trials)
            if trials and is_significant(current, trials[0]):
                current = trials[0]
                diag.selected.append(current)
            else:
                break
    if max_effects >= 2 and ranking:
        joint_pairs(diag, max_nfev=max_nfev, single_start=single_start)
        lookalike_swaps(diag, max_nfev=max_nfev, single_start=single_start)
    if diag.selected:
        diag.final = refit_all(objective, diag.selected[-1])
    outcome.judge(diag)
    diag.seconds = time.perf_counter() - t0
    return diag


#: One-effect candidates whose pairs are all fitted jointly (:func:`joint_pairs`).
JOINT_PAIR_TOP = 4


def joint_pairs(diag: Diagnosis, *, top: int = JOINT_PAIR_TOP, max_nfev: int = 60,
                single_start: bool = False) -> None:
    """Fit every pair of the ``top`` one-effect candidates jointly (``diag.pair_fits``).

    Greedy selection keeps its first pick; when that pick is a look-alike of
    the larger effect (a current offset for a missing load) the right pair is
    never tried. The best joint pair replaces the greedy selection when it is
    significant against its own better half and against a one-effect selection,
    or has a lower held-out cost than a two-effect one.
    """
    objective = diag.objective
    done = {frozenset(f.names) for f in diag.second_ranking}
    lead = [f for f in diag.ranking[:top]]
    fits = []
    for i in range(len(lead)):
        for j in range(i + 1, len(lead)):
            pair = (lead[i].names[0], lead[j].names[0])
            if frozenset(pair) in done:
                fits.append(next(f for f in diag.second_ranking if frozenset(f.names) ==
                                 frozenset(pair)))
                continue
            bv = {lead[i].names[0]: lead[i].values, lead[j].names[0]: lead[j].values}
            fits.append(fit_candidates(objective, [CANDIDATES[n] for n in pair],
                                       base_values=bv, max_nfev=max_nfev,
                                       single_start=single_start))
    diag.pair_fits = fits
    if not fits:
        return
    best = min(fits, key=lambda f: f.test_cost)
    halves = [f for f in diag.ranking if f.names[0] in best.names]
    better_half = min(halves, key=lambda f: f.test_cost)
    current = diag.selected[-1] if diag.selected else None
    if not (is_significant(diag.nominal, best) and is_significant(better_half, best)):
        return
    if current is not None and (frozenset(best.names) == frozenset(current.names) or
                                (len(current.names) >= 2 and
                                 best.test_cost >= current.test_cost)):
        return
    # Over one selected effect a pair must pass the test a greedy second effect passes:
    # significant against that effect, not only against its own better half (a motor
    # efficiency within noise was replaced by mass + a coast-down correction 7 % lower).
    if current is not None and len(current.names) == 1 and not is_significant(current, best):
        return
    diag.selected = [better_half, best]


def lookalike_swaps(diag: Diagnosis, *, max_nfev: int = 60, single_start: bool = False) -> None:
    """Fit a selected pair with each member swapped for a known look-alike of it.

    The pairs :func:`joint_pairs` tries come from the four best single effects;
    a look-alike of one member (a missing load for a current offset, whose
    voltage drop an RC branch then mimics) can rank below them and is never
    paired with the other member. The swapped pairs (look-alikes from
    :data:`ems.diagnosis.outcome.SEPARATING`) join ``diag.pair_fits``, so that
    the verdict compares them; one with a lower held-out cost that is
    significant against the model as given replaces the selection.
    """
    from ems.diagnosis.outcome import SEPARATING
    if not diag.selected or len(diag.selected[-1].names) != 2:
        return
    current = diag.selected[-1]
    singles = {f.names[0]: f for f in diag.ranking}
    done = {frozenset(f.names) for f in diag.pair_fits + diag.second_ranking}
    best = current
    for name in current.names:
        other = next(n for n in current.names if n != name)
        for key in SEPARATING:
            if name not in key or len(key) != 2:
                continue
            partner = next(iter(key - {name}))
            pair = frozenset((partner, other))
            if partner in current.names or partner not in singles or pair in done:
                continue
            done.add(pair)
            bv = {partner: singles[partner].values, other: singles[other].values}
            fit = fit_candidates(diag.objective, [CANDIDATES[partner], CANDIDATES[other]],
                                 base_values=bv, max_nfev=max_nfev, single_start=single_start)
            diag.pair_fits.append(fit)
            if fit.test_cost < best.test_cost and is_significant(diag.nominal, fit):
                best = fit
    if best is not current:
        halves = [singles[n] for n in best.names]
        diag.selected = [min(halves, key=lambda f: f.test_cost), best]
