"""Fit the parametric models of the shipped presets to the QSS-Toolbox maps.

The presets may not carry the QSS maps themselves; they carry these fits,
with the fit error stated. Run with the QSS CSVs present:

    python scripts/fit_qss_maps.py ems/data/qss

Motor and generator: P_loss = c0 + c1 w + c2 w^2 + c3 T^2 + c4 w T^2
(non-negative least squares over the map's valid cells, after QSS scaling).
Engine: Willans line p_mf = (p_me + p_me0(w)) / e(w), e and p_me0 quadratic
in w, fitted to the Otto map at its self-consistent displacement.
"""

import sys
from pathlib import Path

import numpy as np
from scipy.optimize import nnls

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))
from ems.components.electric_machine import _read_limit_csv, _read_matrix_csv  # noqa: E402


def fit_machine(qss, stem, scale, generator=False):
    w, t, k = _read_matrix_csv(qss / f"{stem}_eta_map_qss_original.csv")
    lw, lt = _read_limit_csv(qss / f"{stem}_limits_qss_original.csv")
    t = t * scale
    W, T = np.meshgrid(w, t, indexing="ij")
    valid = (k > 0) & (k < 5) & (W > 0) & (T != 0) & (np.abs(T) <= np.interp(W, lw, lt * scale))
    loss = (W * T * (k - 1))[valid] if not generator else (W * T * (1 - k))[valid]
    A = np.column_stack([np.ones(valid.sum()), W[valid], W[valid] ** 2, T[valid] ** 2,
                         W[valid] * T[valid] ** 2])
    c, _ = nnls(A, loss)
    pred = A @ c
    power = np.abs(W * T)[valid]
    eta_true = np.where(T[valid] > 0, 1 / k[valid], k[valid]) if not generator else k[valid]
    eta_fit = np.where(T[valid] > 0, power / (power + pred), (power - pred) / power)
    return c, np.sqrt(np.mean((pred - loss) ** 2)), np.max(np.abs(eta_fit - eta_true)), \
        np.sqrt(np.mean((eta_fit - eta_true) ** 2)), float((lt * scale * lw).max())


def fit_engine(qss, lhv=42.7e6):
    w, pme, fuel = _read_matrix_csv(qss / "ce_fuel_map_qss_original_otto_pme.csv")
    vd = 2.9676e4 / lhv  # self-consistent displacement of the map [m^3]
    a = np.empty(w.size)
    b = np.empty(w.size)
    for i, wi in enumerate(w):
        pmf = fuel[i] * lhv * 4 * np.pi / (vd * wi)
        b[i], a[i] = np.polyfit(pme, pmf, 1)
    e = 1 / b
    p0 = a / b
    ce = np.polyfit(w, e, 2)[::-1]
    cp = np.polyfit(w, p0, 2)[::-1]
    W, P = np.meshgrid(w, pme, indexing="ij")
    model = (P + np.polyval(cp[::-1], W)) / np.polyval(ce[::-1], W) * vd * W / (4 * np.pi) / lhv
    rel = np.abs(model - fuel) / fuel
    return ce, cp, vd * 1000, float(np.max(rel)), float(np.sqrt(np.mean(rel ** 2)))


if __name__ == "__main__":
    qss = Path(sys.argv[1] if len(sys.argv) > 1 else "ems/data/qss")
    for label, stem, scale, gen in (("motor x5", "em", 5, False), ("generator x6", "eg", 6, True)):
        c, rmse, emax, erms, pmax = fit_machine(qss, stem, scale, gen)
        print(f"{label}: loss_coefficients = {np.array2string(c, separator=', ', precision=6)}"
              f"  rmse {rmse:.0f} W, efficiency error max {emax:.3f} rms {erms:.3f},"
              f" peak power {pmax:.0f} W")
    ce, cp, vd, emax, erms = fit_engine(qss)
    print(f"engine: efficiency_coefficients = {np.array2string(ce, separator=', ')}\n"
          f"        friction_pme_coefficients_pa = {np.array2string(cp, separator=', ')}\n"
          f"        (map displacement {vd:.3f} L) fuel-flow error max {emax:.3%} rms {erms:.3%}")
