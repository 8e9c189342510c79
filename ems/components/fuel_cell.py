"""PEM fuel-cell system: polarisation curve, stack, balance of plant, hydrogen.

Cell voltage (seed 002 eq. 1-5, with losses written as positive drops):

    V = E_rev - (R T / (2 alpha F)) ln((i + i_loss) / i0) - i ASR
        - m i^k ln(1 - i / i_L)           (concentration term as eq. 5)
    E_rev = E0 + (R T / 2F) ln(p_H2 p_O2^0.5 / p_H2O)     (eq. 2)

Stack of N cells of active area A: I = i A (eq. 6), P = N V I (eq. 7),
efficiency V / 1.482 (eq. 8, HHV). Hydrogen: n = I N / (2 F) mol/s (eq. 9),
mass flow M_H2 n (eq. 10). The system delivers the stack power less the
balance of plant, P_bop = P_bop0 + k_comp I (compressor and fans roughly
proportional to the air flow, i.e. the current).

A tabulated polarisation curve (current density, cell voltage) is accepted
instead of the equation.

References
----------
Seed 002 sec. 2.3.2-2.3.3; C. Spiegel, *PEM Fuel Cell Modeling and
Simulation Using MATLAB*, Academic Press 2008; J. Larminie, A. Dicks, *Fuel
Cell Systems Explained*, 2nd ed., Wiley 2003, ch. 3.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ems.errors import EmsInputError

FARADAY_C_PER_MOL = 96485.33212
GAS_CONSTANT_J_PER_MOL_K = 8.314462618
H2_MOLAR_MASS_KG_PER_MOL = 2.01588e-3
H2_LHV_J_PER_KG = 119.96e6


@dataclass(frozen=True)
class PolarisationParams:
    """Parameters of the cell polarisation equation (seed 002 eq. 1-5).

    Attributes
    ----------
    e0_v : float
        Standard EMF G_f,liq / 2F [V] (1.229 V at 25 C).
    temperature_k : float
        Cell temperature [K].
    p_h2_atm, p_o2_atm, p_h2o_atm : float
        Partial pressures [atm] (eq. 2; liquid water: p_H2O = 1).
    alpha : float
        Charge transfer coefficient [-].
    i0_a_m2 : float
        Exchange current density [A/m^2].
    i_loss_a_m2 : float
        Internal (crossover) current density [A/m^2].
    asr_ohm_m2 : float
        Area-specific resistance [Ohm m^2].
    m_v : float
        Concentration amplification constant m [V (A/m^2)^-k].
    k : float
        Mass-transport exponent k [-].
    i_limit_a_m2 : float
        Limiting current density i_L [A/m^2].
    """

    e0_v: float = 1.229
    temperature_k: float = 333.15
    p_h2_atm: float = 1.0
    p_o2_atm: float = 0.21
    p_h2o_atm: float = 1.0
    alpha: float = 0.5
    i0_a_m2: float = 0.1
    i_loss_a_m2: float = 20.0
    asr_ohm_m2: float = 3.0e-5
    m_v: float = 3.0e-5
    k: float = 1.0
    i_limit_a_m2: float = 12000.0


def cell_voltage_v(params: PolarisationParams, current_density_a_m2):
    """Cell voltage [V] from the polarisation equation at a current density [A/m^2]."""
    i = np.asarray(current_density_a_m2, float)
    p = params
    if np.any(i < 0) or np.any(i >= p.i_limit_a_m2):
        raise EmsInputError(f"current density must be in [0, {p.i_limit_a_m2}) A/m2",
                            parameter="fuel_cell.current_density")
    rt = GAS_CONSTANT_J_PER_MOL_K * p.temperature_k
    e_rev = p.e0_v + rt / (2 * FARADAY_C_PER_MOL) * np.log(
        p.p_h2_atm * np.sqrt(p.p_o2_atm) / p.p_h2o_atm)
    v_act = rt / (2 * p.alpha * FARADAY_C_PER_MOL) * np.log((i + p.i_loss_a_m2) / p.i0_a_m2)
    v_ohm = i * p.asr_ohm_m2
    v_conc = -p.m_v * i ** p.k * np.log(1 - i / p.i_limit_a_m2)
    return e_rev - v_act - v_ohm - v_conc


@dataclass(frozen=True, eq=False)
class FuelCellSystem:
    """Fuel-cell stack with balance of plant.

    Attributes
    ----------
    n_cells : int
        Cells in series [-].
    cell_area_m2 : float
        Active area per cell [m^2].
    current_density_a_m2, cell_voltage_v : ndarray
        Polarisation curve (tabulated or evaluated from
        :class:`PolarisationParams`) [A/m^2], [V].
    bop_constant_w : float
        Balance-of-plant power while running [W].
    bop_per_ampere_w : float
        Compressor/fan power per ampere of stack current [W/A].
    idle_power_w : float
        Net power while idling (on, no load requested) [W].
    max_net_power_w : float
        Rated net power; the curve is used up to this or to its peak [W].
    name : str
        Where the parameters come from.
    """

    n_cells: int
    cell_area_m2: float
    current_density_a_m2: np.ndarray
    cell_voltage_v: np.ndarray
    bop_constant_w: float = 0.0
    bop_per_ampere_w: float = 0.0
    idle_power_w: float = 0.0
    max_net_power_w: float = np.inf
    name: str = ""

    def __post_init__(self):
        i = np.asarray(self.current_density_a_m2, float)
        v = np.asarray(self.cell_voltage_v, float)
        if i.shape != v.shape or i.size < 2 or np.any(np.diff(i) <= 0):
            raise EmsInputError("polarisation curve needs increasing current densities with "
                                "one voltage each", parameter="fuel_cell.polarisation")
        if np.any(np.diff(v) > 1e-12):
            raise EmsInputError("cell voltage must not rise with current density",
                                parameter="fuel_cell.polarisation")
        object.__setattr__(self, "current_density_a_m2", i)
        object.__setattr__(self, "cell_voltage_v", v)

    # ---------------------------------------------------------------- curves
    def stack_current_a(self, current_density_a_m2):
        """Stack current I = i A [A] (seed 002 eq. 6)."""
        return np.asarray(current_density_a_m2, float) * self.cell_area_m2

    def stack_voltage_v(self, current_density_a_m2):
        """Stack voltage N V(i) [V]."""
        return self.n_cells * np.interp(current_density_a_m2, self.current_density_a_m2,
                                        self.cell_voltage_v)

    def net_power_w(self, current_density_a_m2):
        """System net power: stack power N V I (eq. 7) less balance of plant [W]."""
        i = np.asarray(current_density_a_m2, float)
        current = self.stack_current_a(i)
        return self.stack_voltage_v(i) * current - self.bop_power_w(current)

    def bop_power_w(self, stack_current_a):
        """Balance-of-plant power at a stack current [W]."""
        return self.bop_constant_w + self.bop_per_ampere_w * np.asarray(stack_current_a, float)

    def hydrogen_rate_kg_s(self, stack_current_a):
        """Hydrogen mass flow M_H2 I N / (2 F) [kg/s] (seed 002 eq. 9-10)."""
        return (H2_MOLAR_MASS_KG_PER_MOL * np.asarray(stack_current_a, float) * self.n_cells
                / (2 * FARADAY_C_PER_MOL))

    def operating_table(self, n_points: int = 201):
        """Net power [W] against hydrogen rate, stack voltage, current, BoP power.

        Covers the rising branch of the net-power curve from the current
        density where the net power is zero up to the peak (or the rated
        power), so it can be inverted: net power -> operating point.

        Returns
        -------
        dict of ndarray
            ``net_power_w`` (increasing), ``hydrogen_kg_s``, ``stack_voltage_v``,
            ``stack_current_a``, ``bop_power_w``, ``current_density_a_m2``.
        """
        i = np.linspace(self.current_density_a_m2[0], self.current_density_a_m2[-1], 4000)
        net = self.net_power_w(i)
        peak = int(np.argmax(net))
        lo = int(np.argmax(net > 0)) if np.any(net > 0) else 0
        if net[peak] <= 0:
            raise EmsInputError("the fuel-cell system never delivers net power: balance of "
                                "plant exceeds the stack power", parameter="fuel_cell")
        i_rising = i[lo:peak + 1]
        net_rising = net[lo:peak + 1]
        top = min(net_rising[-1], self.max_net_power_w)
        levels = np.linspace(0.0, top, n_points)
        i_at = np.interp(levels, net_rising, i_rising)
        current = self.stack_current_a(i_at)
        return {
            "net_power_w": levels,
            "hydrogen_kg_s": self.hydrogen_rate_kg_s(current),
            "stack_voltage_v": self.stack_voltage_v(i_at),
            "stack_current_a": current,
            "bop_power_w": self.bop_power_w(current),
            "current_density_a_m2": i_at,
        }

    def stack_efficiency_hhv(self, current_density_a_m2):
        """Stack efficiency V_cell / 1.482 V on the higher heating value (seed 002 eq. 8)."""
        return np.interp(current_density_a_m2, self.current_density_a_m2,
                         self.cell_voltage_v) / 1.482

    def system_efficiency(self, net_power_w):
        """Net power over hydrogen LHV power [-] at a net power [W]."""
        table = self.operating_table()
        h2 = np.interp(net_power_w, table["net_power_w"], table["hydrogen_kg_s"])
        return np.asarray(net_power_w, float) / (h2 * H2_LHV_J_PER_KG)


def fuel_cell_from_equation(params: PolarisationParams, *, n_cells, cell_area_m2,
                            n_points: int = 200, **kwargs) -> FuelCellSystem:
    """A :class:`FuelCellSystem` with its curve evaluated from the polarisation equation."""
    i = np.linspace(0.0, 0.98 * params.i_limit_a_m2, n_points)
    v = cell_voltage_v(params, i)
    keep = v > 0.05
    return FuelCellSystem(n_cells, cell_area_m2, i[keep], v[keep], **kwargs)
