"""The compiled forward-dynamic loop: driver, vehicle, APU dynamics, plant step.

One fine step (length dt, default 10 ms) of :func:`forward_steps`:

1. the driver turns the speed error into an acceleration request; the
   motor's torque limit (at the actual speed), neutral gear and the brake
   force limit cut it (anti-windup: the integral stops while they do);
2. the vehicle speed is integrated: v(t + dt) = v + a dt, the step driven
   at its mean speed as the quasi-static step is;
3. the wheel-to-bus chain (:func:`ems.powertrains.drivetrain.drivetrain_point`)
   gives the motor's electrical power at that speed and acceleration;
4. the supervisor's control, held between its samples, passes through the
   APU dynamics (genset speed state with ramp and inertia, start-up,
   fuel-cell power lag, compressor temperature shutdown);
5. the plant's own step (:func:`ems.powertrains.plant.plant_step`) moves
   battery and APU, exactly as in the quasi-static loop.

Supervisors are sampled at their own instants (flags prepared by
:mod:`ems.forward.simulate`); built-in ones decide inside this loop through
the same dispatch as the quasi-static loop (:func:`ems.strategies.dispatch.decide`).
"""

from __future__ import annotations

import numba
import numpy as np
from numba import njit

from ems.components.engine import engine_fuel_power_w
from ems.components.interpolation import interp1_clamped
from ems.forward.drivetrain import accel_at_force, accel_at_torque_limit
from ems.forward.params import (D_ACC_GEN, D_AMB_COMP, D_COMP, D_FC_LAG, D_FC_RATED, D_INERTIA,
                                D_J_GEN, D_MAX_COMP, D_MIN_GEN, D_PREVIEW, D_RAMP,
                                D_RESTART_COMP, D_RISE_COMP, D_START, D_START_S, D_TAU_COMP,
                                D_TAU_FC, D_TAU_GEN)
# The plant's packed tables: their slots and views (one definition, in ems.layout).
from ems.layout import (DRIVE_OUT_ELECTRICAL_POWER, DRIVE_OUT_FEASIBLE, DRIVE_OUT_FORCE,
                        DRIVE_OUT_FRICTION, DRIVE_OUT_FUEL, DRIVE_OUT_LIMIT,
                        DRIVE_OUT_MACHINE_LOSS, DRIVE_OUT_ROTOR, DRIVE_OUT_SPEED, DRIVE_OUT_TORQUE,
                        DRIVE_OUT_TORQUE_REQUEST, DRIVE_OUT_TRANSMISSION_LOSS,
                        DRIVE_OUT_UNTRANSMITTED, DRIVE_OUT_WHEEL_POWER, N_DRIVE_OUT)
from ems.layout import (APU_MODE_AT_POINT, APU_MODE_AT_POWER, APU_MODE_OFF, CONTROL_KEEP_ON,
                        CONTROL_KEEP_ON_OR_TORQUE, CONTROL_MODE, CONTROL_POWER,
                        CONTROL_POWER_OR_SPEED, CONTROL_SPEED, CONTROL_TORQUE, DRIVER_BRAKE_FORCE,
                        DRIVER_FEEDFORWARD, DRIVER_INTEGRAL_LIMIT, DRIVER_KI, DRIVER_KP,
                        DRIVER_PERFECT, N_CONTROL)
from ems.layout import (APU_EXTRA_INERTIA_FUEL, APU_EXTRA_START_FUEL, APU_EXTRA_STARTING,
                        N_APU_EXTRA, N_WORK_COLUMNS, N_WORK_ROWS)
from ems.layout import (APU_FUEL_CELL, APU_GENSET, DC_APU_KIND, DC_FUEL_LHV,
                        ENGINE_AUXILIARY_POWER, ENGINE_IDLE_POWER, FUEL_CELL_IDLE_POWER,
                        GENSET_OUT_ENGINE_SPEED, GENSET_OUT_ENGINE_TORQUE, GENSET_RATIO,
                        N_GENSET_OUT, T_ENGINE_FUEL, T_ENGINE_SCALARS, T_ENGINE_SPEED_GRID,
                        T_ENGINE_TORQUE_GRID, T_FC_SCALARS, T_GENSET_SCALARS, T_LINE_POWER_W,
                        T_LINE_SPEED, T_LINE_TORQUE, matrix, table)
from ems.powertrains.drivetrain import drivetrain_point, wheel_force_n
from ems.powertrains.plant import (APU_ON, N_SIGNALS, S_APU_ON, S_APULOSS, S_FUEL, S_PAPU,
                                   S_PFUEL, S_UBATT, genset_point_packed, plant_step)
from ems.strategies.dispatch import decide

# Forward state (besides the plant state x).
(F_V, F_INT, F_WG, F_PFC, F_TC, F_START, F_SHUT, F_WASON, F_E2, F_EMAX, F_TOUT, F_DIST,
 F_PBUS_SUM, F_PBUS_OBS, F_UBATT, F_NSHUT, F_SAMPLE_T, F_TIME) = range(18)
N_FSTATE = 18

#: Fine-step record: driver and vehicle, the demand chain, the added states.
RECORD = ("speed_mps", "reference_speed_mps", "acceleration_mps2", "accelerator", "brake",
          "wheel_power_w", "shaft_speed_rad_s", "shaft_torque_nm", "transmission_loss_w",
          "rotor_kinetic_w", "friction_brake_w", "motor_loss_w", "untransmitted_wheel_w",
          "motor_power_w", "auxiliary_power_w", "bus_power_w", "genset_speed_state_rad_s",
          "fuel_cell_power_state_w", "compressor_temp_k", "apu_start_fuel_w",
          "genset_inertia_fuel_w", "engine_fuel_power_w")
(R_V, R_VREF, R_A, R_ACCEL, R_BRAKE, R_PWHEEL, R_SPEED, R_TORQUE, R_TLOSS, R_ROTOR, R_FRICTION,
 R_MLOSS, R_NEUTRAL, R_PEL, R_AUX, R_PBUS, R_WG, R_PFC, R_TC, R_START_FUEL,
 R_INERTIA_FUEL, R_ENGINE_FUEL) = range(len(RECORD))

#: ``dc[DC_APU_KIND]`` of a conventional vehicle (no plant step: engine on the wheels).
CONVENTIONAL = -1
N_RECORD = len(RECORD)

#: Code of a step whose speed the motor cannot deliver (perfect driver only).
MOTOR_LIMIT = 20
#: Band of the speed-tracking tolerance [m/s] (2 km/h).
TRACE_BAND_MPS = 2.0 / 3.6


@njit(cache=True, error_model="numpy")
def _genset_dynamics(u, fs, dt, dyn, pack, offs, shp, u_eff, extra, gtmp):
    """Held genset control -> effective control; ``extra`` = (start fuel, inertia fuel, on)."""
    mode = int(u[CONTROL_MODE])
    ws = 0.0
    ts = 0.0
    if mode == APU_MODE_AT_POINT and u[CONTROL_SPEED] > 0.0:
        ws = u[CONTROL_SPEED]
        ts = u[CONTROL_TORQUE]
    elif mode == APU_MODE_AT_POWER and u[CONTROL_POWER] > 0.0:
        grid = table(pack, offs, T_LINE_POWER_W)
        ws = interp1_clamped(u[CONTROL_POWER], grid, table(pack, offs, T_LINE_SPEED))
        ts = interp1_clamped(u[CONTROL_POWER], grid, table(pack, offs, T_LINE_TORQUE))
    target_on = ws > 0.0
    if dyn[D_START] > 0.5 and target_on and fs[F_WASON] < 0.5:
        fs[F_START] = dyn[D_START_S]
    fs[F_WASON] = 1.0 if target_on else 0.0
    if not target_on:
        fs[F_START] = 0.0
    es = table(pack, offs, T_ENGINE_SCALARS)
    idle_fuel = es[ENGINE_IDLE_POWER] + es[ENGINE_AUXILIARY_POWER]
    u_eff[CONTROL_MODE] = u[CONTROL_MODE]
    u_eff[CONTROL_POWER_OR_SPEED] = u[CONTROL_POWER_OR_SPEED]
    u_eff[CONTROL_KEEP_ON_OR_TORQUE] = u[CONTROL_KEEP_ON_OR_TORQUE]
    if fs[F_START] > 1e-12:
        # Cranking: idle fuel, no output; the speed state waits.
        fs[F_START] -= dt
        u_eff[CONTROL_MODE] = APU_MODE_OFF
        u_eff[CONTROL_POWER_OR_SPEED] = 0.0
        u_eff[CONTROL_KEEP_ON_OR_TORQUE] = 0.0
        extra[APU_EXTRA_START_FUEL] = idle_fuel
        extra[APU_EXTRA_STARTING] = 1.0
        if dyn[D_RAMP] < 0.5:
            fs[F_WG] = 0.0
        return
    if dyn[D_RAMP] < 0.5:
        fs[F_WG] = ws
        return
    w0 = fs[F_WG]
    dw = (ws - w0) * (1.0 - np.exp(-dt / dyn[D_TAU_GEN]))
    lim = dyn[D_ACC_GEN] * dt
    dw = min(max(dw, -lim), lim)
    w1 = w0 + dw
    if abs(ws - w1) < 1e-9 * max(ws, 1.0):
        w1 = ws
    fs[F_WG] = w1
    w_op = 0.5 * (w0 + w1)
    if not target_on:
        # Engine off, the set spins down on its own losses.
        u_eff[CONTROL_MODE] = APU_MODE_OFF
        u_eff[CONTROL_POWER_OR_SPEED] = 0.0
        u_eff[CONTROL_KEEP_ON_OR_TORQUE] = 0.0
        return
    if w_op < dyn[D_MIN_GEN]:
        u_eff[CONTROL_MODE] = APU_MODE_OFF
        u_eff[CONTROL_POWER_OR_SPEED] = 0.0
        u_eff[CONTROL_KEEP_ON_OR_TORQUE] = 0.0
        extra[APU_EXTRA_START_FUEL] = idle_fuel
        extra[APU_EXTRA_STARTING] = 1.0
        return
    if w0 == ws and w1 == ws:
        return  # at its command: the control as the supervisor gave it
    torque = ts * min(1.0, w_op / ws)
    u_eff[CONTROL_MODE] = APU_MODE_AT_POINT
    u_eff[CONTROL_SPEED] = w_op
    u_eff[CONTROL_TORQUE] = torque
    if dyn[D_INERTIA] > 0.5:
        genset_point_packed(w_op, torque, pack, offs, shp, gtmp)
        ratio = table(pack, offs, T_GENSET_SCALARS)[GENSET_RATIO]
        alpha_engine = ratio * dw / dt
        ew, et = table(pack, offs, T_ENGINE_SPEED_GRID), table(pack, offs, T_ENGINE_TORQUE_GRID)
        efuel = matrix(pack, offs, shp, T_ENGINE_FUEL)
        w_engine, t_engine = gtmp[GENSET_OUT_ENGINE_SPEED], gtmp[GENSET_OUT_ENGINE_TORQUE]
        extra[APU_EXTRA_INERTIA_FUEL] = (
            engine_fuel_power_w(w_engine, t_engine + dyn[D_J_GEN] * alpha_engine, es, ew, et,
                                efuel)
            - engine_fuel_power_w(w_engine, t_engine, es, ew, et, efuel))


@njit(cache=True, error_model="numpy")
def _fuel_cell_dynamics(u, fs, dt, dyn, pack, offs, u_eff, extra):
    """Held fuel-cell control -> effective control (start-up, power lag, compressor latch)."""
    on = int(u[CONTROL_MODE]) == APU_MODE_AT_POWER and (u[CONTROL_POWER] > 0.0
                                                        or u[CONTROL_KEEP_ON] > 0.5)
    if dyn[D_START] > 0.5 and on and fs[F_WASON] < 0.5:
        fs[F_START] = dyn[D_START_S]
    fs[F_WASON] = 1.0 if on else 0.0
    u_eff[CONTROL_MODE] = u[CONTROL_MODE]
    u_eff[CONTROL_POWER_OR_SPEED] = u[CONTROL_POWER_OR_SPEED]
    u_eff[CONTROL_KEEP_ON_OR_TORQUE] = u[CONTROL_KEEP_ON_OR_TORQUE]
    if not on:
        fs[F_START] = 0.0
        fs[F_PFC] = 0.0
        return
    if fs[F_SHUT] > 0.5 or fs[F_START] > 1e-12:
        if fs[F_START] > 1e-12:
            fs[F_START] -= dt
            extra[APU_EXTRA_STARTING] = 1.0
        u_eff[CONTROL_MODE] = APU_MODE_OFF
        u_eff[CONTROL_POWER_OR_SPEED] = 0.0
        u_eff[CONTROL_KEEP_ON_OR_TORQUE] = 0.0
        fs[F_PFC] = 0.0
        return
    target = u[CONTROL_POWER] if u[CONTROL_POWER] > 0.0 else \
        table(pack, offs, T_FC_SCALARS)[FUEL_CELL_IDLE_POWER]
    if dyn[D_FC_LAG] > 0.5:
        fs[F_PFC] += (target - fs[F_PFC]) * (1.0 - np.exp(-dt / dyn[D_TAU_FC]))
        if abs(target - fs[F_PFC]) < 1e-9 * max(target, 1.0):
            fs[F_PFC] = target
        if fs[F_PFC] != target:
            u_eff[CONTROL_MODE] = APU_MODE_AT_POWER
            u_eff[CONTROL_POWER] = max(fs[F_PFC], 1e-9)
            u_eff[CONTROL_KEEP_ON] = 1.0
    else:
        fs[F_PFC] = target


@njit(cache=True, error_model="numpy")
def forward_steps(i0, i1, code, params, memory, x, fs, u, t_f, vref, grade_f, aux_f, gear_f,
                  cyc_k, sample_start, sample_end_s, sample_dt_s, p_preview, drv, dyn, veh,
                  ratios, mw, mt, mtab, mlw, mlt, pack, offs, shp, dc, acc, x_cyc, codes,
                  store, fine, fine_sig, fine_x):
    """Advance fine steps ``i0 .. i1 - 1``; return the number done.

    ``code`` >= 0: a built-in supervisor decides at each sample start;
    ``code`` < 0: the control ``u`` is held (the Python loop calls this per
    sample). ``acc`` accumulates the time integrals of the record and the
    plant signals per cycle step; ``x_cyc`` receives the state at the end
    of each cycle step, ``codes`` the first non-zero code in it. ``code``
    is compiled as a literal, one specialisation per decision
    (:func:`ems.strategies.dispatch.decide`; pass
    :func:`~ems.strategies.dispatch.literal_code`).
    """
    numba.literally(code)
    kind = int(dc[DC_APU_KIND])
    out = np.empty(N_DRIVE_OUT)
    sig = np.empty(N_SIGNALS)
    xn = np.empty(x.size)
    u_eff = np.zeros(N_CONTROL)
    work = np.empty((N_WORK_ROWS, N_WORK_COLUMNS))
    gtmp = np.empty(N_GENSET_OUT)
    extra = np.zeros(N_APU_EXTRA)
    rec = np.empty(N_RECORD)
    n_fine = t_f.size - 1
    perfect = drv[DRIVER_PERFECT] > 0.5
    f_brake = drv[DRIVER_BRAKE_FORCE]
    for i in range(i0, i1):
        if code >= 0 and sample_start[i]:
            p_obs = p_preview[i] if dyn[D_PREVIEW] > 0.5 else fs[F_PBUS_OBS]
            decide(code, sample_end_s[i], x, p_obs, sample_dt_s[i], fs[F_UBATT], pack, offs,
                    shp, dc, params, memory, u)
        dt = t_f[i + 1] - t_f[i]
        v = fs[F_V]
        gear = gear_f[i]
        grade = grade_f[i]
        accel = 0.0
        brake = 0.0
        if perfect:
            v_next = vref[i + 1]
            a = (v_next - v) / dt
            v_mean = 0.5 * (v_next + v)
        else:
            err = vref[i] - v
            a_ff = (vref[i + 1] - vref[i]) / dt
            a = (drv[DRIVER_FEEDFORWARD] * a_ff + drv[DRIVER_KP] * err
                 + drv[DRIVER_KI] * fs[F_INT])
            saturated = False
            force = wheel_force_n(v + 0.5 * a * dt, a, grade, veh)
            if force > 0.0:
                if ratios[gear] <= 0.0:
                    a = accel_at_force(v, 0.0, grade, dt, veh)
                    saturated = True
                else:
                    drivetrain_point(v + 0.5 * a * dt, a, grade, gear, veh, ratios, mw, mt, mtab,
                                     mlw, mlt, out)
                    if out[DRIVE_OUT_TORQUE_REQUEST] > out[DRIVE_OUT_LIMIT]:
                        a = accel_at_torque_limit(v, a, grade, gear, dt, veh, ratios, mw, mt,
                                                  mtab, mlw, mlt, out)
                        saturated = True
            elif force < -f_brake:
                a = accel_at_force(v, -f_brake, grade, dt, veh)
                saturated = True
            if v + a * dt < 0.0:
                # The brakes hold the vehicle at standstill.
                a = -v / dt
            if not saturated:
                limit = drv[DRIVER_INTEGRAL_LIMIT]
                fs[F_INT] = min(max(fs[F_INT] + err * dt, -limit), limit)
            v_next = v + a * dt
            v_mean = 0.5 * (v_next + v)
        drivetrain_point(v_mean, a, grade, gear, veh, ratios, mw, mt, mtab, mlw, mlt, out)
        if out[DRIVE_OUT_TORQUE] > 0.0 and out[DRIVE_OUT_LIMIT] > 0.0:
            accel = out[DRIVE_OUT_TORQUE] / out[DRIVE_OUT_LIMIT]
        if out[DRIVE_OUT_FORCE] < 0.0:
            brake = -out[DRIVE_OUT_FORCE] / f_brake
        p_bus = out[DRIVE_OUT_ELECTRICAL_POWER] + aux_f[i]
        extra[APU_EXTRA_START_FUEL] = 0.0
        extra[APU_EXTRA_INERTIA_FUEL] = 0.0
        extra[APU_EXTRA_STARTING] = 0.0
        if kind == APU_GENSET:
            _genset_dynamics(u, fs, dt, dyn, pack, offs, shp, u_eff, extra, gtmp)
        elif kind == APU_FUEL_CELL:
            _fuel_cell_dynamics(u, fs, dt, dyn, pack, offs, u_eff, extra)
        else:
            u_eff[CONTROL_MODE] = u[CONTROL_MODE]
            u_eff[CONTROL_POWER_OR_SPEED] = u[CONTROL_POWER_OR_SPEED]
            u_eff[CONTROL_KEEP_ON_OR_TORQUE] = u[CONTROL_KEEP_ON_OR_TORQUE]
        if kind == CONVENTIONAL:
            # The engine drives the wheels: its fuel is the chain's, as in
            # ems.simulate._conventional_result.
            sig[:] = 0.0
            sig[S_PFUEL] = out[DRIVE_OUT_FUEL]
            sig[S_FUEL] = out[DRIVE_OUT_FUEL] / dc[DC_FUEL_LHV]
            sig[S_APULOSS] = out[DRIVE_OUT_FUEL] - out[DRIVE_OUT_SPEED] * out[DRIVE_OUT_TORQUE]
            sig[S_APU_ON] = 1.0
            xn[:] = x
            c = 0
        else:
            c = plant_step(x, u_eff, p_bus, dt, pack, offs, shp, dc, sig, xn, work)
        if c == 0 and perfect and out[DRIVE_OUT_FEASIBLE] < 0.5:
            c = MOTOR_LIMIT
        add = extra[APU_EXTRA_START_FUEL] + extra[APU_EXTRA_INERTIA_FUEL]
        if add != 0.0:
            sig[S_PFUEL] += add
            sig[S_APULOSS] += add
            if kind == APU_GENSET:
                sig[S_FUEL] = sig[S_PFUEL] / dc[DC_FUEL_LHV]
        if extra[APU_EXTRA_STARTING] > 0.5:
            sig[S_APU_ON] = 1.0
            xn[APU_ON] = 1.0
        if kind == APU_FUEL_CELL and dyn[D_COMP] > 0.5:
            p_net = sig[S_PAPU] if sig[S_APU_ON] > 0.5 else 0.0
            steady = dyn[D_AMB_COMP] + dyn[D_RISE_COMP] * max(p_net, 0.0) / dyn[D_FC_RATED]
            fs[F_TC] += (steady - fs[F_TC]) * (1.0 - np.exp(-dt / dyn[D_TAU_COMP]))
            if fs[F_SHUT] < 0.5 and fs[F_TC] > dyn[D_MAX_COMP]:
                fs[F_SHUT] = 1.0
                fs[F_NSHUT] += 1.0
            elif fs[F_SHUT] > 0.5 and fs[F_TC] < dyn[D_RESTART_COMP]:
                fs[F_SHUT] = 0.0
        fs[F_UBATT] = sig[S_UBATT]
        x[:] = xn
        fs[F_V] = v_next
        e_end = v_next - vref[i + 1]
        fs[F_E2] += e_end * e_end * dt
        fs[F_EMAX] = max(fs[F_EMAX], abs(e_end))
        if abs(e_end) > TRACE_BAND_MPS:
            fs[F_TOUT] += dt
        fs[F_DIST] += v_mean * dt
        fs[F_TIME] += dt
        fs[F_PBUS_SUM] += p_bus * dt
        fs[F_SAMPLE_T] += dt
        if i + 1 == n_fine or sample_start[i + 1]:
            fs[F_PBUS_OBS] = fs[F_PBUS_SUM] / fs[F_SAMPLE_T]
            fs[F_PBUS_SUM] = 0.0
            fs[F_SAMPLE_T] = 0.0
        rec[R_V] = v_mean
        rec[R_VREF] = 0.5 * (vref[i] + vref[i + 1])
        rec[R_A] = a
        rec[R_ACCEL] = accel
        rec[R_BRAKE] = brake
        rec[R_PWHEEL] = out[DRIVE_OUT_WHEEL_POWER]
        rec[R_SPEED] = out[DRIVE_OUT_SPEED]
        rec[R_TORQUE] = out[DRIVE_OUT_TORQUE]
        rec[R_TLOSS] = out[DRIVE_OUT_TRANSMISSION_LOSS]
        rec[R_ROTOR] = out[DRIVE_OUT_ROTOR]
        rec[R_FRICTION] = out[DRIVE_OUT_FRICTION]
        rec[R_MLOSS] = out[DRIVE_OUT_MACHINE_LOSS]
        rec[R_NEUTRAL] = out[DRIVE_OUT_UNTRANSMITTED]
        rec[R_PEL] = out[DRIVE_OUT_ELECTRICAL_POWER]
        rec[R_AUX] = aux_f[i]
        rec[R_PBUS] = p_bus
        rec[R_WG] = fs[F_WG]
        rec[R_PFC] = fs[F_PFC]
        rec[R_TC] = fs[F_TC]
        rec[R_START_FUEL] = extra[APU_EXTRA_START_FUEL]
        rec[R_INERTIA_FUEL] = extra[APU_EXTRA_INERTIA_FUEL]
        rec[R_ENGINE_FUEL] = out[DRIVE_OUT_FUEL]
        k = cyc_k[i]
        for j in range(N_RECORD):
            acc[k, j] += rec[j] * dt
        for j in range(N_SIGNALS):
            acc[k, N_RECORD + j] += sig[j] * dt
        if codes[k] == 0 and c != 0:
            codes[k] = c
        x_cyc[k + 1] = x
        if store:
            fine[i] = rec
            fine_sig[i] = sig
            fine_x[i + 1] = x
    return i1 - i0
