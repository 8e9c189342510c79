"""The packed-table layout (ems.layout): names match slots, vehicles pack what the names say."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest

import ems
from ems import layout
from ems.components.converter import DcDcConverter
from ems.cycles import DriveCycle
from ems.layout import ApuKind, ConverterMode, named_tables
from ems.powertrains.plant import build_plant
from ems.presets import load_vehicle

SHORT = DriveCycle("short", np.arange(6.0), np.array([0.0, 2.0, 4.0, 4.0, 2.0, 0.0]))


@pytest.mark.parametrize("names, count, last", [
    (layout.TABLES, layout.N_TABLES, layout.T_FC_HYDROGEN_PER_AMPERE),
    (layout.DC_SLOTS, layout.N_DC, layout.DC_FUEL_LHV),
    (layout.BATTERY_SCALARS, layout.N_BATTERY_SCALARS, layout.BATTERY_V_MAX),
    (layout.BATTERY_OUT, layout.N_BATTERY_OUT, layout.BATTERY_OUT_HEAT),
    (layout.GENSET_SCALARS, layout.N_GENSET_SCALARS, layout.GENSET_GENERATOR_MAX_SPEED),
    (layout.GENSET_OUT, layout.N_GENSET_OUT, layout.GENSET_OUT_MECHANICAL_POWER),
    (layout.ENGINE_SCALARS, layout.N_ENGINE_SCALARS, layout.ENGINE_MAX_SPEED),
    (layout.FUEL_CELL_SCALARS, layout.N_FUEL_CELL_SCALARS, layout.FUEL_CELL_LHV),
    (layout.BODY_SCALARS, layout.N_BODY_SCALARS, layout.BODY_MASS),
    (layout.DRIVE_SCALARS, layout.DRIVE_ENGINE_SCALARS, layout.DRIVE_ENGINE),
    (layout.DRIVE_OUT, layout.N_DRIVE_OUT, layout.DRIVE_OUT_FUEL),
    (layout.CONTROL_SLOTS, layout.N_CONTROL, layout.CONTROL_KEEP_ON_OR_TORQUE),
    (layout.PARALLEL_CONTROL_SLOTS, layout.N_PARALLEL_CONTROL, layout.PARALLEL_CONTROL_MODE),
    (layout.DRIVER_SLOTS, layout.N_DRIVER, layout.DRIVER_INTEGRAL_LIMIT),
])
def test_each_name_list_matches_its_slot_constants(names, count, last):
    assert len(names) == count == last + 1
    assert len(set(names)) == count


def test_groups_cover_the_tables_in_order():
    starts = sorted(layout.GROUPS.values())
    assert starts[0][0] == 0
    for (a, n), (b, _) in zip(starts, starts[1:]):
        assert a + n == b
    assert starts[-1][0] + starts[-1][1] == layout.N_TABLES
    with pytest.raises(ValueError, match="battery tables are 5 arrays"):
        layout.pack_arrays([np.zeros(1)] * 4, [], [], [])


@pytest.mark.parametrize("name", ["series_phev", "microcab_h2ev", "han_agv", "bev"])
def test_a_vehicle_packs_what_the_names_say(name):
    vehicle = load_vehicle(name)
    plant = build_plant(vehicle, SHORT)
    pack, offs, shp, dc = plant.arrays
    assert offs.size == layout.N_TABLES + 1 and dc.size == layout.N_DC
    tables = named_tables(pack, offs, shp)
    b = vehicle.battery
    assert tables["battery_scalars"].size == layout.N_BATTERY_SCALARS
    assert tables["battery_scalars"][layout.BATTERY_CAPACITY_C] == b.capacity_c
    assert tables["battery_scalars"][layout.BATTERY_SOC_MAX] == b.soc_max
    assert tables["battery_scalars"][layout.BATTERY_V_MIN] == b.min_voltage_v
    if vehicle.kind == "series":
        assert dc[layout.DC_APU_KIND] == ApuKind.GENSET
        engine = vehicle.genset.engine
        assert tables["engine_scalars"][layout.ENGINE_IDLE_POWER] == engine.idle_power_w
        assert tables["engine_scalars"][layout.ENGINE_AUXILIARY_POWER] == engine.auxiliary_power_w
        assert tables["engine_fuel_rate_kg_s"].shape == engine.fuel_rate_kg_s.shape
        tr = vehicle.genset.transmission
        assert tables["genset_scalars"][layout.GENSET_RATIO] == \
            tr.gear_ratios[0] * tr.final_drive_ratio
        np.testing.assert_array_equal(tables["line_power_w"], plant.operating_line.power_w)
        assert dc[layout.DC_FUEL_LHV] == engine.fuel_lhv_j_per_kg
    elif vehicle.kind == "fuel_cell":
        assert dc[layout.DC_APU_KIND] == ApuKind.FUEL_CELL
        assert dc[layout.DC_CONVERTER_MODE] == vehicle.dcdc.mode
        assert dc[layout.DC_EFFICIENCY] == vehicle.dcdc.efficiency
        fc = vehicle.fuel_cell
        assert tables["fuel_cell_scalars"][layout.FUEL_CELL_IDLE_POWER] == fc.idle_power_w
        assert tables["fuel_cell_scalars"][layout.FUEL_CELL_N_CELLS] == fc.n_cells
        np.testing.assert_array_equal(tables["fuel_cell_net_power_w"],
                                      plant.fuel_cell_table["net_power_w"])
    else:
        assert dc[layout.DC_APU_KIND] == ApuKind.NONE


def test_control_slots_name_each_meaning_of_a_slot():
    # The per-mode names are the two meanings of one slot each.
    assert layout.CONTROL_POWER == layout.CONTROL_SPEED == layout.CONTROL_POWER_OR_SPEED
    assert layout.CONTROL_KEEP_ON == layout.CONTROL_TORQUE == layout.CONTROL_KEEP_ON_OR_TORQUE
    assert layout.CONTROL_MODE not in (layout.CONTROL_POWER, layout.CONTROL_TORQUE)
    # The plain integers compiled code compares are the enums' values.
    assert [layout.APU_MODE_OFF, layout.APU_MODE_AT_POWER, layout.APU_MODE_AT_POINT] == \
        [int(m) for m in layout.ApuMode]
    assert [layout.PARALLEL_MODE_OFF, layout.PARALLEL_MODE_ON, layout.PARALLEL_MODE_NO_REGEN] == \
        [int(m) for m in layout.ParallelMode]
    from ems.powertrains import parallel
    assert (parallel.U_GEAR, parallel.U_ENGINE_TORQUE, parallel.U_MODE, parallel.MODE_ON) == \
        (layout.PARALLEL_CONTROL_GEAR, layout.PARALLEL_CONTROL_ENGINE_TORQUE,
         layout.PARALLEL_CONTROL_MODE, layout.ParallelMode.ON)


def test_an_imposed_power_plan_sets_the_named_slots():
    from ems.strategies.imposed import Imposed
    controls = Imposed.from_power([0.0, 5e3, 20e3], min_power_w=10e3).controls
    assert controls.shape == (3, layout.N_CONTROL)
    off, on = layout.ApuMode.OFF, layout.ApuMode.AT_POWER
    np.testing.assert_array_equal(controls[:, layout.CONTROL_MODE], [off, off, on])
    np.testing.assert_array_equal(controls[:, layout.CONTROL_POWER], [0.0, 0.0, 20e3])


def test_the_driver_packs_what_the_names_say():
    from ems.forward.params import DriverParams, pack_driver
    driver = DriverParams(perfect=False, kp_per_s=2.5, ki_per_s2=0.75, feedforward_gain=0.9,
                          max_brake_decel_mps2=4.0, integral_limit_m=3.0)
    drv = pack_driver(driver, 1500.0)
    assert drv.size == layout.N_DRIVER
    assert drv[layout.DRIVER_PERFECT] == 0.0
    assert drv[layout.DRIVER_KP] == 2.5 and drv[layout.DRIVER_KI] == 0.75
    assert drv[layout.DRIVER_FEEDFORWARD] == 0.9
    assert drv[layout.DRIVER_BRAKE_FORCE] == 4.0 * 1500.0
    assert drv[layout.DRIVER_INTEGRAL_LIMIT] == 3.0
    assert pack_driver(DriverParams(perfect=True), 1500.0)[layout.DRIVER_PERFECT] == 1.0


def test_converter_modes_are_an_enum():
    assert DcDcConverter().mode is ConverterMode.IDEAL and not DcDcConverter().may_tie_stack
    assert DcDcConverter(step_up_bypass=True).mode is ConverterMode.STEP_UP_BYPASS
    assert DcDcConverter(present=False).mode is ConverterMode.ABSENT
    assert DcDcConverter(present=False).may_tie_stack


# Raw offsets into the packed arrays: the patterns a slot name replaces.
_RAW = re.compile(r"\b(?:dc|offs|shp)\[\d|_v\(pack|_m\(pack|\.arrays\[\d|\.tables\[\d"
                  # the control vectors and the packed driver
                  r"|\b(?:u|u_eff|cand|drv)\[\d|\bcontrols\[[^\]]*,\s*\d\]"
                  # the plant step's scratch rows (WORK_*), the forward loop's APU-dynamics
                  # additions (APU_EXTRA_*)
                  r"|\bwork\[\d+\s*,|\bextra\[\d"
                  # the scratch rows' shape written as numbers (N_WORK_ROWS, N_WORK_COLUMNS)
                  r"|np\.(?:empty|zeros|full)\(\(\d+,\s*8\)")
#: State vectors named in some modules only (the plant state SOC, V_RC, TEMP, APU_ON of
#: ems.powertrains.plant, the ODE state IVP_* of the reference forward model, the
#: plant's scratch rows WORK_*), with the raw indexing each replaced.
_RAW_IN = {
    "forward/ivp.py": re.compile(r"\b(?:y|dy|x|xn|x0)\[\d|\b(?:dy|x|xn)\[:\d"),
    "dp/general.py": re.compile(r"\b(?:x|xn)\[\d"),
    "powertrains/plant.py": re.compile(r"\bwork\[\d"),
    "forward/loop.py": re.compile(r"\b(?:x|xn)\[\d"),
    "dp/solver.py": re.compile(r"\b(?:x|xn)\[\d"),
    "simulate.py": re.compile(r"\b(?:x|xn)\[\d"),
    "strategies/ecms.py": re.compile(r"\b(?:x|xn)\[\d"),
    "strategies/rules.py": re.compile(r"\b(?:x|xn)\[\d"),
}
#: Modules allowed an exception (none left).
_KNOWN: set = set()


def test_no_module_outside_the_layout_indexes_packed_arrays_by_number():
    root = Path(ems.__file__).resolve().parent
    offenders = []
    for path in root.rglob("*.py"):
        rel = path.relative_to(root).as_posix()
        if rel == "layout.py" or rel in _KNOWN:
            continue
        local = _RAW_IN.get(rel)
        for number, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if _RAW.search(line) or (local is not None and local.search(line)):
                offenders.append(f"{rel}:{number}: {line.strip()}")
    assert not offenders, "\n".join(offenders)
    # The check can fail: it sees the pattern it looks for.
    assert _RAW.search("kind = int(dc[0])") and _RAW.search("es = _v(pack, offs, _GEN + 6)")
    assert _RAW.search("mode = int(u[0])") and _RAW.search("a = drv[3] * a_ff")
    assert _RAW.search("controls[on, 1] = p[on]") and not _RAW.search("u[CONTROL_POWER] > 0.0")
    assert _RAW.search("i_dens = work[2, 5]") and _RAW.search("extra[2] = 1.0")
    assert not _RAW.search("work[WORK_TIED, :] = np.nan")
    assert _RAW.search("work = np.empty((2, 8))")
    assert not _RAW.search("work = np.empty((N_WORK_ROWS, N_WORK_COLUMNS))")
    assert _RAW_IN["forward/ivp.py"].search("dy[2:5] = (xn[:3] - x[:3]) / _H")
    assert _RAW_IN["dp/general.py"].search("x[0] = soc_grid[i]")
    assert _RAW_IN["powertrains/plant.py"].search("bout = work[1]")
