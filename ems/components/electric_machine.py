"""Electric machines (motor and generator): maps with torque limits, both quadrants.

A machine is a table on speed x torque and a torque limit curve. The table
holds either the QSS-Toolbox "power factor" k(w, T), with electrical power
P = w T k (k = 1/eta motoring, eta generating), interpolated as the toolbox
does, or the electrical power itself. Constant efficiency and a parametric
loss model (copper, iron and friction losses) are built into the same form.

References
----------
QSS-Toolbox "Electric Motor" / "Electric Generator" blocks and their scaling
factor (torque axis and limit scaled, efficiencies unchanged):
``ems/data/qss/README.md``; L. Guzzella, A. Sciarretta, *Vehicle Propulsion
Systems*, 3rd ed., sec. 4.3 (loss models).
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np
from numba import njit

from ems.components.interpolation import interp2
from ems.errors import EmsInputError

FACTOR = "factor"
POWER = "power"


@dataclass(frozen=True, eq=False)
class MachineMap:
    """Electric machine on a speed x torque grid.

    Attributes
    ----------
    speed_grid_rad_s : ndarray
        Speed axis [rad/s], increasing.
    torque_grid_nm : ndarray
        Torque axis [N m], increasing, both signs for a motor.
    table : ndarray, shape (n_speed, n_torque)
        ``kind == "factor"``: P_el = w T table (QSS convention);
        ``kind == "power"``: P_el = table [W].
    kind : str
        ``"factor"`` or ``"power"``.
    limit_speed_rad_s, limit_torque_nm : ndarray
        Torque limit curve |T| <= T_max(w) [rad/s], [N m].
    max_speed_rad_s : float
        Highest speed [rad/s].
    inertia_kg_m2 : float
        Rotor inertia [kg m^2] (adds J dw/dt to the torque, QSS convention).
    name : str
        Where the map comes from.
    """

    speed_grid_rad_s: np.ndarray
    torque_grid_nm: np.ndarray
    table: np.ndarray
    kind: str
    limit_speed_rad_s: np.ndarray
    limit_torque_nm: np.ndarray
    max_speed_rad_s: float
    inertia_kg_m2: float = 0.0
    name: str = ""

    def max_torque_nm(self, speed_rad_s):
        """Torque limit at a speed [N m] (linear in the limit curve, held beyond it)."""
        return np.interp(speed_rad_s, self.limit_speed_rad_s, self.limit_torque_nm)

    def scaled(self, factor: float) -> "MachineMap":
        """QSS scaling: torque axis and limit times ``factor``, efficiencies unchanged."""
        table = self.table if self.kind == FACTOR else self.table * factor
        return replace(self, torque_grid_nm=self.torque_grid_nm * factor, table=table,
                       limit_torque_nm=self.limit_torque_nm * factor,
                       name=f"{self.name} x{factor:g}")

    @property
    def max_power_w(self) -> float:
        """Peak mechanical power on the limit curve [W]."""
        w = np.linspace(0, self.max_speed_rad_s, 400)
        return float(np.max(w * self.max_torque_nm(w)))


@njit(cache=True, error_model="numpy", inline="always")
def machine_power_point_w(speed_rad_s, torque_nm, speed_grid, torque_grid, table, factor_map):
    """Electrical power [W] of a machine map at one point (the map's one equation).

    ``factor_map``: the table is the QSS power factor k and P_el = w T k
    (0 at zero speed or torque); otherwise the table is P_el itself. The
    map is interpolated bilinearly, extrapolating (QSS Lookup blocks).
    """
    value = interp2(speed_rad_s, torque_nm, speed_grid, torque_grid, table)
    if factor_map:
        return 0.0 if (speed_rad_s == 0 or torque_nm == 0) else speed_rad_s * torque_nm * value
    return value


@njit(cache=True, error_model="numpy", inline="always")
def generator_output_power_w(speed_rad_s, torque_nm, speed_grid, torque_grid, table, factor_map):
    """Electrical output [W] of a generator map at one point, torque absorbed >= 0.

    A genset's generator map is indexed by the torque it absorbs (positive),
    not by the motor convention of :func:`machine_power_point_w`. With a
    ``factor`` map the table is the efficiency, P_el = w T eta; extrapolating
    a QSS efficiency map below its first torque column can leave [0, 1], so
    eta is held inside it. Otherwise the table is P_el itself.
    """
    value = interp2(speed_rad_s, torque_nm, speed_grid, torque_grid, table)
    if factor_map:
        return speed_rad_s * torque_nm * min(max(value, 0.0), 1.0)
    return value


@njit(cache=True, error_model="numpy", inline="always")
def _interp_held(x, xp, fp):
    """``np.interp(x, xp, fp)`` for one x, operation for operation (so bit for bit, tested):
    numba's own ``np.interp`` builds arrays for a scalar and costs three times more."""
    n = xp.size
    if x >= xp[n - 1]:
        return fp[n - 1]
    if x < xp[0]:
        return fp[0]
    j, hi = 0, n - 1  # xp[j] <= x < xp[hi]
    while hi - j > 1:
        mid = (j + hi) >> 1
        if xp[mid] <= x:
            j = mid
        else:
            hi = mid
    if xp[j] == x:
        return fp[j]
    slope = (fp[j + 1] - fp[j]) / (xp[j + 1] - xp[j])
    value = slope * (x - xp[j]) + fp[j]
    if np.isnan(value):  # NumPy's fallbacks for an infinite slope
        value = slope * (x - xp[j + 1]) + fp[j + 1]
        if np.isnan(value) and fp[j] == fp[j + 1]:
            value = fp[j]
    return value


@njit(cache=True, error_model="numpy", inline="always")
def machine_torque_limit_nm(speed_rad_s, limit_speed, limit_torque):
    """Torque limit [N m] at one speed: linear in the limit curve, held beyond it
    (``MachineMap.max_torque_nm`` at one point)."""
    return _interp_held(speed_rad_s, limit_speed, limit_torque)


@njit(cache=True, error_model="numpy", inline="always")
def machine_feasible(speed_rad_s, torque_nm, limit_nm, max_speed_rad_s):
    """Within the torque limit and the speed limit (1e-9 relative slack), one point."""
    return abs(torque_nm) <= limit_nm * (1 + 1e-9) + 1e-9 and \
        speed_rad_s <= max_speed_rad_s * (1 + 1e-9)


@njit(cache=True, error_model="numpy")
def _machine_points(w, t, speed_grid, torque_grid, table, factor_map, limit_speed, limit_torque,
                    max_speed, power, feasible):
    for i in range(w.size):
        power[i] = machine_power_point_w(w[i], t[i], speed_grid, torque_grid, table, factor_map)
        limit = machine_torque_limit_nm(w[i], limit_speed, limit_torque)
        feasible[i] = machine_feasible(w[i], t[i], limit, max_speed)


def machine_tables(machine: MachineMap):
    """The map as the point kernels take it: (speed grid, torque grid, table, factor map,
    limit speeds, limit torques, top speed)."""
    return (np.asarray(machine.speed_grid_rad_s, float), np.asarray(machine.torque_grid_nm, float),
            np.ascontiguousarray(machine.table, dtype=float), machine.kind == FACTOR,
            np.asarray(machine.limit_speed_rad_s, float),
            np.asarray(machine.limit_torque_nm, float), float(machine.max_speed_rad_s))


def electrical_power_w(machine: MachineMap, speed_rad_s, torque_nm):
    """Electrical power of the machine at given shaft speed and torque.

    Positive torque (motoring) draws electrical power, negative torque
    (generating) returns it; for a generator map the torque is the
    absorbed torque and the result is the electrical output. The point
    kernels (:func:`machine_power_point_w`, :func:`machine_feasible`) at
    every point.

    Returns
    -------
    power_w : ndarray
        Electrical power [W], positive when drawn from the bus (motor map).
    feasible : ndarray of bool
        Within the torque limit (1e-9 relative slack) and the speed limit.
    """
    w, t = np.broadcast_arrays(np.asarray(speed_rad_s, float), np.asarray(torque_nm, float))
    power = np.empty(w.size)
    feasible = np.empty(w.size, dtype=np.bool_)
    _machine_points(np.ascontiguousarray(w).ravel(), np.ascontiguousarray(t).ravel(),
                    *machine_tables(machine), power, feasible)
    # ([()] : a NumPy bool for scalar input, as the comparisons of arrays give)
    return power.reshape(w.shape), feasible.reshape(w.shape)[()]


def efficiency_scaled(machine: MachineMap, scale: float) -> MachineMap:
    """The machine with its efficiency times ``scale``: P_el / s motoring, P_el s generating.

    A factor map (P = w T k) gets k / s on its positive-torque columns and k s
    on its negative ones; where the torque axis crosses zero, two knots just
    either side of zero (within 1e-9 of the largest torque, inside the
    smallest nonzero knot) carry the map's own interpolated factor there, so
    that every torque beyond them is scaled exactly. A power map gets its positive entries divided and its negative ones
    multiplied: exact at its grid points, blended between them where the power
    changes sign.
    """
    if not scale > 0:
        raise EmsInputError(f"efficiency scale must be > 0, got {scale}",
                            parameter="motor_efficiency_scale")
    t = np.asarray(machine.torque_grid_nm, float)
    table = np.asarray(machine.table, float)
    if machine.kind != FACTOR:
        table = np.where(table > 0, table / scale, table * scale)
        return replace(machine, table=table, name=f"{machine.name} efficiency x{scale:g}")
    if t[0] < 0 < t[-1]:
        # Knots at -eps and +eps with the map's factor there (a zero-torque column
        # lies between them and is dropped): the map is unchanged outside (-eps, eps).
        eps = min(1e-9 * float(np.max(np.abs(t))), 0.5 * float(np.min(np.abs(t[t != 0]))))
        left = np.array([np.interp(-eps, t, row) for row in table])
        right = np.array([np.interp(eps, t, row) for row in table])
        neg, pos = t < -eps, t > eps
        t = np.concatenate((t[neg], [-eps, eps], t[pos]))
        table = np.column_stack((table[:, neg], left, right, table[:, pos]))
    table = table * np.where(t > 0, 1.0 / scale, np.where(t < 0, scale, 1.0))[None, :]
    return replace(machine, torque_grid_nm=t, table=table,
                   name=f"{machine.name} efficiency x{scale:g}")


def constant_efficiency_machine(efficiency: float, max_power_w: float, max_torque_nm: float,
                                max_speed_rad_s: float, inertia_kg_m2: float = 0.0,
                                name: str = "constant efficiency") -> MachineMap:
    """A machine with the same efficiency everywhere and a torque/power limit.

    P_el = w T / eta when motoring, w T eta when generating.
    """
    if not 0 < efficiency <= 1:
        raise EmsInputError(f"efficiency must be in (0, 1], got {efficiency}",
                            parameter="efficiency")
    w_grid = np.linspace(0.0, max_speed_rad_s, 41)
    # Knots just either side of zero torque keep the factor constant in each
    # quadrant (interpolating from 1 at T = 0 would bend the efficiency).
    tiny = 1e-9 * max_torque_nm
    t_grid = np.array([-max_torque_nm, -tiny, tiny, max_torque_nm])
    table = np.empty((w_grid.size, 4))
    table[:, :2] = efficiency
    table[:, 2:] = 1.0 / efficiency
    limit = np.minimum(max_torque_nm, max_power_w / np.maximum(w_grid, 1e-9))
    return MachineMap(w_grid, t_grid, table, FACTOR, w_grid, limit, max_speed_rad_s,
                      inertia_kg_m2, name)


def loss_model_machine(coefficients, max_power_w, max_torque_nm, max_speed_rad_s,
                       inertia_kg_m2=0.0, n_speed=61, n_torque=81, name="loss model",
                       generator_only=False):
    """A machine whose losses are P_loss = c0 + c1 w + c2 w^2 + c3 T^2 + c4 w T^2.

    Constant (c0, e.g. inverter), friction (c1 w), iron/windage (c2 w^2) and
    copper (c3 T^2, plus c4 w T^2 for frequency-dependent resistance) losses;
    tabulated as electrical power P_el = w T + P_loss on a speed x torque grid.
    At standstill with zero torque the machine draws nothing.

    Parameters
    ----------
    coefficients : sequence of 5 float
        c0 [W], c1 [W s/rad], c2 [W s^2/rad^2], c3 [W/(N m)^2], c4 [W s/(rad (N m)^2)].
    max_power_w, max_torque_nm, max_speed_rad_s : float
        Limits: |T| <= min(T_max, P_max / w).
    generator_only : bool
        Torque axis 0..T_max only (a generator absorbing torque, output
        P = w T - P_loss).
    """
    c = np.asarray(coefficients, float)
    if c.shape != (5,) or np.any(c < 0):
        raise EmsInputError("loss-model coefficients must be 5 non-negative numbers "
                            "(c0, c1, c2, c3, c4)", parameter="loss_coefficients")
    w = np.linspace(0.0, max_speed_rad_s, n_speed)
    t = np.linspace(0.0 if generator_only else -max_torque_nm, max_torque_nm, n_torque)
    W, T = np.meshgrid(w, t, indexing="ij")
    loss = c[0] + c[1] * W + c[2] * W ** 2 + c[3] * T ** 2 + c[4] * W * T ** 2
    loss = np.where((W == 0) & (T == 0), 0.0, loss)
    table = (W * T - loss) if generator_only else (W * T + loss)
    limit = np.minimum(max_torque_nm, max_power_w / np.maximum(w, 1e-9))
    return MachineMap(w, t, table, POWER, w, limit, max_speed_rad_s, inertia_kg_m2, name)


def _read_matrix_csv(path: Path):
    rows = [line for line in path.read_text().splitlines() if line and not line.startswith("#")]
    header = rows[0].split(",")
    try:
        cols = np.array([float(x) for x in header[1:]])
        data = np.array([[float(x) for x in r.split(",")] for r in rows[1:]])
    except ValueError as exc:
        raise EmsInputError(f"not a QSS matrix CSV ({exc})", source=str(path)) from None
    return data[:, 0], cols, data[:, 1:]


def _read_limit_csv(path: Path):
    rows = [line for line in path.read_text().splitlines() if line and not line.startswith("#")]
    data = np.array([[float(x) for x in r.split(",")[:2]] for r in rows[1:]])
    return data[:, 0], data[:, 1]


def read_qss_map_pair(map_path, limits_path):
    """A QSS matrix CSV and its limit curve: (rows, columns, table, limit x, limit y)."""
    map_path, limits_path = Path(map_path), Path(limits_path)
    for p in (map_path, limits_path):
        if not p.is_file():
            raise EmsInputError("file not found", source=str(p))
    return (*_read_matrix_csv(map_path), *_read_limit_csv(limits_path))


def machine_from_qss_csv(map_path, limits_path, scaling_factor: float = 1.0,
                         inertia_kg_m2: float = 0.0) -> MachineMap:
    """Read a QSS-Toolbox motor or generator map (CSV export) and scale it.

    Parameters
    ----------
    map_path : path-like
        Matrix CSV: first column speed [rad/s], header row torque [N m],
        cells the QSS power factor (1/eta motoring, eta generating).
    limits_path : path-like
        Two columns: speed [rad/s], maximum torque [N m].
    scaling_factor : float
        QSS scaling factor (torque axis and limit).
    """
    w, t, table, lw, lt = read_qss_map_pair(map_path, limits_path)
    base = MachineMap(w, t, table, FACTOR, lw, lt, float(lw.max()), inertia_kg_m2,
                      name=f"QSS {Path(map_path).stem}")
    return base.scaled(scaling_factor) if scaling_factor != 1.0 else base


def machine_from_qss_mat(*paths, scaling_factor: float = 1.0, inertia_kg_m2: float = 0.0,
                         prefix: str = "EM") -> MachineMap:
    """Read a QSS-Toolbox machine map from its original ``.mat`` files.

    The toolbox stores the map and its axes as separate variables, in one
    file or several: ``eta_<P>_map`` (power factor, speed x torque),
    ``w_<P>_row`` [rad/s], ``T_<P>_col`` [N m], and the limit curve
    ``T_<P>_max`` over ``w_<P>_max`` [rad/s], [N m], where ``<P>`` is ``EM``
    for a motor and ``EG`` for a generator.

    Parameters
    ----------
    *paths : path-like
        The ``.mat`` files; their variables are merged.
    scaling_factor : float
        QSS scaling factor (torque axis and limit).
    prefix : str
        ``"EM"`` or ``"EG"``.
    """
    from scipy.io import loadmat

    data: dict = {}
    for p in paths:
        p = Path(p)
        if not p.is_file():
            raise EmsInputError("file not found", source=str(p))
        try:
            data.update({k: v for k, v in loadmat(p).items() if not k.startswith("__")})
        except Exception as exc:  # scipy raises several types for a broken file
            raise EmsInputError(f"not a readable MATLAB file ({exc})", source=str(p)) from None
    names = {"map": f"eta_{prefix}_map", "row": f"w_{prefix}_row", "col": f"T_{prefix}_col",
             "tmax": f"T_{prefix}_max", "wmax": f"w_{prefix}_max"}
    missing = [v for v in names.values() if v not in data]
    if missing:
        raise EmsInputError(f"variables {', '.join(missing)} missing (found: "
                            f"{', '.join(sorted(data))})", source=", ".join(map(str, paths)))
    w = np.asarray(data[names["row"]], float).ravel()
    t = np.asarray(data[names["col"]], float).ravel()
    table = np.asarray(data[names["map"]], float)
    if table.shape != (w.size, t.size):
        raise EmsInputError(f"{names['map']} has shape {table.shape}, expected "
                            f"({w.size}, {t.size}) from its axes", source=str(paths[0]))
    lw = np.asarray(data[names["wmax"]], float).ravel()
    lt = np.asarray(data[names["tmax"]], float).ravel()
    base = MachineMap(w, t, table, FACTOR, lw, lt, float(lw.max()), inertia_kg_m2,
                      name=f"QSS {Path(paths[0]).stem}")
    return base.scaled(scaling_factor) if scaling_factor != 1.0 else base


# ------------------------------------------------------- one operating point (compiled)
@njit(cache=True, error_model="numpy")
def machine_point_w(speed_rad_s, torque_nm, speed_grid, torque_grid, table, is_factor,
                    limit_speed, limit_torque, max_speed_rad_s):
    """Electrical power [W] of a machine at one point, and whether it is within its limits.

    The three point kernels above in one call, for compiled callers that
    want both (the parallel hybrid's plant step): :func:`machine_power_point_w`,
    :func:`machine_torque_limit_nm` and :func:`machine_feasible`.

    Parameters
    ----------
    speed_rad_s, torque_nm : float
        Shaft speed [rad/s] and torque [N m] (negative: generating).
    speed_grid, torque_grid, table : ndarray
        :class:`MachineMap` grids and table.
    is_factor : bool
        True for a ``"factor"`` map.
    limit_speed, limit_torque : ndarray
        The torque limit curve [rad/s], [N m].
    max_speed_rad_s : float
        Top speed [rad/s].

    Returns
    -------
    power_w : float
        Positive when drawn from the bus.
    feasible : bool
    """
    power = machine_power_point_w(speed_rad_s, torque_nm, speed_grid, torque_grid, table,
                                  is_factor)
    limit = machine_torque_limit_nm(speed_rad_s, limit_speed, limit_torque)
    return power, machine_feasible(speed_rad_s, torque_nm, limit, max_speed_rad_s)
