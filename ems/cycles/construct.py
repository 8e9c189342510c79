"""Drive cycles built from operation tables.

The regulation defines ECE-15 and EUDC not as a list of speeds but as a short
table of operations (idle, accelerate, cruise, decelerate, change gear), each
with a duration and an end speed. :func:`trace_from_operations` turns such a
table into a sampled trace by linear ramps. The AGV cycle of the seed 000
paper is built the same way from the shape its text describes.

Run ``python -m ems.cycles.construct [DIR]`` to regenerate the bundled CSVs
(``ECE15.csv``, ``EUDC.csv``, ``NEDC.csv``, ``AGV.csv``); a test checks that
the shipped files equal what this module builds.

References
----------
UNECE Regulation No. 83, Revision 4, Annex 4a, Appendix 1: Table 1
(elementary urban cycle, ECE-15) and Table 2 (extra-urban cycle, EUDC).
Directive 70/220/EEC as amended by 98/69/EC carries the same tables.
"""

from __future__ import annotations

import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ems.cycles.drive_cycle import DriveCycle, concatenate

KMH = 1 / 3.6


@dataclass(frozen=True)
class Operation:
    """One row of an operation table.

    Parameters
    ----------
    kind : str
        ``idle``, ``accelerate``, ``steady``, ``decelerate`` or ``gear_change``.
    duration_s : float
        Duration of the operation [s].
    end_speed_mps : float
        Speed at the end of the operation [m/s]; the speed changes linearly
        from the previous operation's end speed.
    nominal_acceleration_mps2 : float
        Acceleration printed in the regulation's table [m/s^2] (rounded
        there to 0.01); kept to check the table, not used to build it.
    gear : int
        Manual-gearbox gear during the operation (0: neutral or clutch
        disengaged, which includes gear changes).
    """

    kind: str
    duration_s: float
    end_speed_mps: float
    nominal_acceleration_mps2: float = 0.0
    gear: int = 0


def _op(kind, duration_s, end_kmh, accel=0.0, gear=0):
    return Operation(kind, float(duration_s), end_kmh * KMH, accel, gear)


#: UNECE R83 Annex 4a App. 1 Table 1, operations 1-25 (195 s, 1.013 km).
#: The gear change of operation 22 falls inside the final deceleration
#: (35 -> 32 km/h), as in the regulation's figure.
ECE15_OPERATIONS = (
    _op("idle", 11, 0),
    _op("accelerate", 4, 15, 1.04, 1),
    _op("steady", 8, 15, 0, 1),
    _op("decelerate", 2, 10, -0.69, 1),
    _op("decelerate", 3, 0, -0.92),
    _op("idle", 21, 0),
    _op("accelerate", 5, 15, 0.83, 1),
    _op("gear_change", 2, 15),
    _op("accelerate", 5, 32, 0.94, 2),
    _op("steady", 24, 32, 0, 2),
    _op("decelerate", 8, 10, -0.75, 2),
    _op("decelerate", 3, 0, -0.92),
    _op("idle", 21, 0),
    _op("accelerate", 5, 15, 0.83, 1),
    _op("gear_change", 2, 15),
    _op("accelerate", 9, 35, 0.62, 2),
    _op("gear_change", 2, 35),
    _op("accelerate", 8, 50, 0.52, 3),
    _op("steady", 12, 50, 0, 3),
    _op("decelerate", 8, 35, -0.52, 3),
    _op("steady", 13, 35, 0, 3),
    _op("gear_change", 2, 32, -0.42),
    _op("decelerate", 7, 10, -0.86, 2),
    _op("decelerate", 3, 0, -0.92),
    _op("idle", 7, 0),
)

#: UNECE R83 Annex 4a App. 1 Table 2, operations 1-21 (400 s, 6.955 km).
EUDC_OPERATIONS = (
    _op("idle", 20, 0),
    _op("accelerate", 5, 15, 0.83, 1),
    _op("gear_change", 2, 15),
    _op("accelerate", 9, 35, 0.62, 2),
    _op("gear_change", 2, 35),
    _op("accelerate", 8, 50, 0.52, 3),
    _op("gear_change", 2, 50),
    _op("accelerate", 13, 70, 0.43, 4),
    _op("steady", 50, 70, 0, 5),
    _op("decelerate", 8, 50, -0.69, 4),
    _op("steady", 69, 50, 0, 4),
    _op("accelerate", 13, 70, 0.43, 4),
    _op("steady", 50, 70, 0, 5),
    _op("accelerate", 35, 100, 0.24, 5),
    _op("steady", 30, 100, 0, 5),
    _op("accelerate", 20, 120, 0.28, 5),
    _op("steady", 10, 120, 0, 5),
    _op("decelerate", 16, 80, -0.69, 5),
    _op("decelerate", 8, 50, -1.04, 5),
    _op("decelerate", 10, 0, -1.39),
    _op("idle", 20, 0),
)

#: Seed 000 AGV: top speed [m/s] and acceleration/deceleration [m/s^2].
AGV_TOP_SPEED_MPS = 7.5
AGV_ACCELERATION_MPS2 = 1.2
AGV_PART_CYCLE_S = 169.0
AGV_PART_CYCLES = 12
AGV_FINAL_STANDSTILL_S = 240.0


def agv_part_operations() -> tuple[Operation, ...]:
    """One AGV part cycle (169 s): two trips at 7.5 m/s, each ending at a stop.

    Assumptions (the paper gives the shape only in words and figures):

    * 12 part cycles + 240 s standstill = 2268 s, so one part cycle is
      (2268 - 240) / 12 = 169 s.
    * Every acceleration and deceleration is at 1.2 m/s^2 between standstill
      and 7.5 m/s (6.25 s each): the paper's maximum acceleration and mean
      deceleration.
    * Two trips per part cycle, placed on the times the paper reads off its
      Fig. 9 (part cycle 2, starting at 169 s): full power at about 175 s
      and 245 s (the ends of the two accelerations), standstill 220-240 s
      and from about 320 s to the end of the part cycle. So: accelerate at
      0 s, decelerate from 51 s, stand still 57.25-71 s, accelerate at
      71 s, decelerate from 151 s, stand still 157.25-169 s.
    """
    v, a = AGV_TOP_SPEED_MPS, AGV_ACCELERATION_MPS2
    ramp = v / a
    return (
        Operation("accelerate", ramp, v, a),
        Operation("steady", 51.0 - ramp, v),
        Operation("decelerate", ramp, 0.0, -a),
        Operation("idle", 71.0 - 51.0 - ramp, 0.0),
        Operation("accelerate", ramp, v, a),
        Operation("steady", 151.0 - 71.0 - ramp, v),
        Operation("decelerate", ramp, 0.0, -a),
        Operation("idle", AGV_PART_CYCLE_S - 151.0 - ramp, 0.0),
    )


def trace_from_operations(operations, *, time_step_s: float = 1.0, start_speed_mps=0.0):
    """Sample an operation table as a piecewise-linear speed trace.

    Parameters
    ----------
    operations : sequence of Operation
        The table, in order.
    time_step_s : float
        Sampling step [s]. Operation boundaries that fall between samples
        (the AGV's 6.25 s ramps) are interpolated, so the sampled trace
        reaches 7.5 m/s one sample after the ramp's true end.
    start_speed_mps : float
        Speed before the first operation [m/s].

    Returns
    -------
    time_s, speed_mps : ndarray
        Samples from t = 0 to the table's total duration.
    gear : ndarray of int
        Gear of the operation that covers the interval ending at each sample
        (the backward convention of the plant), 0 at t = 0.
    """
    knots_t = [0.0]
    knots_v = [start_speed_mps]
    for op in operations:
        knots_t.append(knots_t[-1] + op.duration_s)
        knots_v.append(op.end_speed_mps)
    n = int(round(knots_t[-1] / time_step_s)) + 1
    t = np.arange(n) * time_step_s
    v = np.interp(t, knots_t, knots_v)
    covering = np.clip(np.searchsorted(knots_t, t - 1e-9, side="left") - 1, 0, len(operations) - 1)
    gear = np.array([op.gear for op in operations], dtype=np.int64)[covering]
    gear[0] = 0
    return t, np.round(v, 10), gear


REGULATION = ("UNECE Regulation No. 83 Rev. 4, Annex 4a, Appendix 1 (also Directive 70/220/EEC "
              "as amended by 98/69/EC)")
PUBLIC = "public regulatory data (UN/EU regulation); this file: MIT, as ems"


def ece15() -> DriveCycle:
    """The elementary urban cycle ECE-15 (UDC): 195 s, 1.013 km, 50 km/h."""
    t, v, gear = trace_from_operations(ECE15_OPERATIONS)
    return DriveCycle("ECE15", t, v, gear=gear, provenance={
        "description": "ECE-15 elementary urban driving cycle (UDC), 195 s",
        "source": REGULATION + ", Table 1",
        "licence": PUBLIC,
        "made": "ems.cycles.construct.ece15(): the regulation's 25-operation table sampled "
                "at 1 Hz with linear ramps",
    })


def eudc() -> DriveCycle:
    """The extra-urban driving cycle EUDC: 400 s, 6.955 km, 120 km/h."""
    t, v, gear = trace_from_operations(EUDC_OPERATIONS)
    return DriveCycle("EUDC", t, v, gear=gear, provenance={
        "description": "Extra-urban driving cycle (EUDC), 400 s",
        "source": REGULATION + ", Table 2",
        "licence": PUBLIC,
        "made": "ems.cycles.construct.eudc(): the regulation's 21-operation table sampled "
                "at 1 Hz with linear ramps",
    })


def nedc() -> DriveCycle:
    """The NEDC: four ECE-15 then one EUDC, 1180 s, 11.0 km."""
    urban = ece15()
    parts = [urban.with_name(f"ECE15_{i + 1}") for i in range(4)] + [eudc()]
    cycle = concatenate(parts, name="NEDC")
    return DriveCycle("NEDC", cycle.time_s, cycle.speed_mps, gear=cycle.gear, phase=cycle.phase,
                      provenance={
        "description": "New European Driving Cycle: 4 x ECE-15 + EUDC, 1180 s (no 40 s "
                       "pre-idle)",
        "source": REGULATION + ", Tables 1 and 2",
        "licence": PUBLIC,
        "made": "ems.cycles.construct.nedc(): four ECE-15 and one EUDC from their operation "
                "tables, joined at standstill; phase labels ECE15_1..4, EUDC",
    })


def agv() -> DriveCycle:
    """The AGV cycle of the seed 000 paper: 12 part cycles + 240 s standstill = 2268 s."""
    t, v, _ = trace_from_operations(agv_part_operations())
    part = DriveCycle("AGV_part", t, v)
    t_stop = np.arange(0.0, AGV_FINAL_STANDSTILL_S + 0.5)
    stop = DriveCycle("standstill", t_stop, np.zeros_like(t_stop))
    parts = [part.with_name(f"part_{i + 1:02d}") for i in range(AGV_PART_CYCLES)] + [stop]
    cycle = concatenate(parts, name="AGV")
    return DriveCycle("AGV", cycle.time_s, cycle.speed_mps, phase=cycle.phase, provenance={
        "description": "Automated guided vehicle cycle of the HAN University fuel-cell AGV: "
                       "12 part cycles of 169 s + 240 s standstill = 2268 s, 7.5 m/s maximum, "
                       "+-1.2 m/s2",
        "source": "seed 000: HAN University, 'Simulation of the PEM fuel cell hybrid power train "
                  "of an automated guided vehicle and comparison with experimental results', "
                  "section 2.1 and Fig. 1, 9",
        "licence": "constructed by ems from the paper's description; MIT, as ems",
        "made": "ems.cycles.construct.agv(). Assumptions: part cycle (2268-240)/12 = 169 s; two "
                "trips per part cycle at 7.5 m/s; all ramps at 1.2 m/s2 (6.25 s, so the 1 Hz "
                "trace reaches 7.5 m/s at the 7th sample); ramp times read off Fig. 9 (full "
                "power near 175 s and 245 s, standstill 220-240 s and 320-338 s of part cycle 2): "
                "accelerate at 0 s and 71 s, decelerate from 51 s and 151 s of each part cycle; "
                "the part-cycle shape in Fig. 1 is not given numerically, so cruise lengths are "
                "estimates (about 0.98 km per part cycle, 11.8 km per cycle, 337 km in 18 h, "
                "matching the paper's 'over 300 km')",
    })


BUILDERS = {"ECE15": ece15, "EUDC": eudc, "NEDC": nedc, "AGV": agv}


def main(argv=None) -> int:
    """Write the constructed cycles as CSV into a folder (default: the source ``cycles/``)."""
    argv = sys.argv[1:] if argv is None else argv
    folder = Path(argv[0]) if argv else Path(__file__).resolve().parents[2] / "cycles"
    for name, build in BUILDERS.items():
        build().to_csv(folder / f"{name}.csv")
        print(f"wrote {folder / (name + '.csv')}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
