"""Transmissions: fixed ratio and manual gearbox, with efficiency and idling losses.

References
----------
QSS-Toolbox "Manual Gearbox" and "Simple Transmission" blocks (Guzzella &
Amstutz, ETH Zurich; conventions in ``ems/data/qss/README.md``): traction
T_in = (T_out + P0 / w_out) / (e * gamma), braking T_in = (e * T_out +
P0 / w_out) / gamma, w_in = gamma * w_out; idling losses P0 only above a
minimum output speed. Seed 003 sec. 3.3 (gear ratios 9, 7, 5, 4, 3,
e = 0.98, P0 = 300 W) and 3.7 (CE-EG transmission, ratio 1, e = 0.98,
P0 = 200 W).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit


@dataclass(frozen=True)
class Transmission:
    """Fixed-ratio or manual transmission.

    Attributes
    ----------
    gear_ratios : tuple of float
        Ratio input speed / output speed of each gear [-]; one value for a
        fixed-ratio transmission.
    final_drive_ratio : float
        Differential ratio, multiplied with the gear ratio [-].
    efficiency : float
        Mechanical efficiency e [-], applied as in the QSS blocks.
    idle_loss_w : float
        Idling losses P0 [W] while the output turns faster than
        ``min_output_speed_rad_s``.
    min_output_speed_rad_s : float
        Output speed below which no idling losses arise [rad/s] (the QSS
        blocks' "minimum wheel speed beyond which losses are generated";
        default 1 rad/s, below which P0 / w would demand absurd torques
        while creeping off).
    converter_slip_speed_rad_s : float
        Automatic with a torque converter (engine-only vehicles): while
        driving in first gear with the gearbox input slower than this, the
        converter slips and the engine turns at this speed with the same
        torque (coupling phase, torque ratio 1; the slip power is a
        transmission loss; from second gear on it is locked) [rad/s];
        0: no converter (a locked or manual drivetrain).
    lockup_min_speed_mps : float
        Automatic: below this vehicle speed the converter's lock-up clutch is
        open, so a decelerating engine idles instead of cutting its fuel off
        (it would stall otherwise) [m/s]; 0: cut-off at every speed.
    gear_rule : str
        Manual gearbox: ``"auto"`` follows the cycle's gear signal where it
        has one and otherwise picks the feasible gear with the least input
        power (:func:`select_gear_least_loss`); ``"cycle"`` requires the
        signal; ``"least_loss"`` always chooses.
    """

    gear_ratios: tuple = (1.0,)
    final_drive_ratio: float = 1.0
    efficiency: float = 1.0
    idle_loss_w: float = 0.0
    min_output_speed_rad_s: float = 1.0
    gear_rule: str = "auto"
    converter_slip_speed_rad_s: float = 0.0
    lockup_min_speed_mps: float = 0.0

    @property
    def is_manual(self) -> bool:
        """True for more than one gear."""
        return len(self.gear_ratios) > 1


def total_ratio(tr: Transmission, gear):
    """Overall ratio for a gear index (1-based; 0 = neutral gives 0) [-]."""
    gear = np.asarray(gear)
    ratios = np.concatenate(([0.0], np.asarray(tr.gear_ratios, float))) * tr.final_drive_ratio
    return ratios[np.clip(gear, 0, len(tr.gear_ratios))]


@njit(cache=True, error_model="numpy", inline="always")
def traction_input_torque_nm(out_torque_nm, out_speed_rad_s, ratio, efficiency, idle_loss_w,
                             min_output_speed_rad_s):
    """Input torque [N m] of one traction point: T_in = (T_out + P0 / w_out) / (e gamma).

    The idling loss P0 [W] counts only above ``min_output_speed_rad_s``. Used
    where the output torque is a drive torque by construction (the genset's
    generator side, :func:`ems.components.engine.genset_point`).
    """
    p0_over_w = idle_loss_w / out_speed_rad_s if out_speed_rad_s > min_output_speed_rad_s \
        else 0.0
    return (out_torque_nm + p0_over_w) / (efficiency * ratio)


@njit(cache=True, error_model="numpy", inline="always")
def input_torque_nm(out_torque_nm, out_speed_rad_s, ratio, efficiency, idle_loss_w,
                    min_output_speed_rad_s):
    """Input torque [N m] of one operating point (module docstring; 0 in neutral, ratio 0).

    Traction (T_out >= 0): (T_out + P0 / w_out) / (e gamma); braking:
    (e T_out + P0 / w_out) / gamma. The point kernel of :func:`input_side`,
    called by the drivetrain chain (:mod:`ems.powertrains.drivetrain`) too.
    """
    if not ratio > 0:
        return 0.0
    if out_torque_nm >= 0:
        return traction_input_torque_nm(out_torque_nm, out_speed_rad_s, ratio, efficiency,
                                        idle_loss_w, min_output_speed_rad_s)
    p0_over_w = idle_loss_w / out_speed_rad_s if out_speed_rad_s > min_output_speed_rad_s \
        else 0.0
    return (efficiency * out_torque_nm + p0_over_w) / ratio


@njit(cache=True, error_model="numpy")
def _input_side_points(w, a, t_out, gamma, efficiency, idle_loss_w, min_speed, speed, accel,
                       torque, loss):
    for i in range(w.size):
        torque[i] = input_torque_nm(t_out[i], w[i], gamma[i], efficiency, idle_loss_w,
                                    min_speed)
        speed[i] = gamma[i] * w[i]
        accel[i] = gamma[i] * a[i]
        # In neutral the wheel torque is not transmitted: what the wheels need
        # is then braking (supplied by the friction brakes) or coasting.
        loss[i] = torque[i] * speed[i] - t_out[i] * w[i] if gamma[i] > 0 else 0.0


def input_side(tr: Transmission, out_speed_rad_s, out_accel_rad_s2, out_torque_nm, gear=1):
    """Speed [rad/s], acceleration [rad/s^2] and torque [N m] at the input shaft.

    Parameters
    ----------
    tr : Transmission
    out_speed_rad_s, out_accel_rad_s2, out_torque_nm : array_like
        Output (wheel) side speed, acceleration and torque.
    gear : array_like of int
        Gear index, 1-based; 0 is neutral (no torque transmitted).

    Returns
    -------
    speed, accel, torque, loss_w : ndarray
        Input side quantities and the transmission loss [W]
        (input power minus output power).
    """
    w = np.asarray(out_speed_rad_s, float)
    gamma = total_ratio(tr, gear) * np.ones_like(w)
    w, a, t_out, gamma = np.broadcast_arrays(w, np.asarray(out_accel_rad_s2, float),
                                             np.asarray(out_torque_nm, float), gamma)
    shape = w.shape
    flat = [np.ascontiguousarray(x, dtype=float).ravel() for x in (w, a, t_out, gamma)]
    speed, accel, torque, loss = (np.empty(flat[0].size) for _ in range(4))
    _input_side_points(*flat, float(tr.efficiency), float(tr.idle_loss_w),
                       float(tr.min_output_speed_rad_s), speed, accel, torque, loss)
    return tuple(x.reshape(shape) for x in (speed, accel, torque, loss))


def select_gear_least_loss(input_power_by_gear_w, feasible_by_gear, moving):
    """The feasible gear with the least input power, per step.

    Parameters
    ----------
    input_power_by_gear_w : ndarray, shape (n_gears, n)
        Power the source needs in each gear [W] (electrical power of a
        motor, fuel power of an engine).
    feasible_by_gear : ndarray of bool, shape (n_gears, n)
        Whether the source can deliver in that gear (speed and torque limits).
    moving : ndarray of bool, shape (n,)
        Steps with the vehicle moving; standing steps get gear 0 (neutral).

    Returns
    -------
    gear : ndarray of int
        1-based gear; where no gear is feasible, the lowest gear (the
        infeasibility is then reported by the caller).
    """
    cost = np.where(feasible_by_gear, input_power_by_gear_w, np.inf)
    best = np.argmin(cost, axis=0) + 1
    none = ~np.any(feasible_by_gear, axis=0)
    best = np.where(none, 1, best)
    return np.where(moving, best, 0)
