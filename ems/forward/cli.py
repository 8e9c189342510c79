"""``ems compare-forward``: quasi-static against forward-dynamic, with the difference by cause."""

from __future__ import annotations

import math

from ems import io_safety, limits
from ems.errors import EmsInputError
from ems.arguments import (SPEED_UNIT_COLUMNS, check_soc, cycle_of,
                           strategy_params, vehicle_changes)
from ems.kpis import unit_suffix
from ems.tables import format_table

RUN_COLUMNS = (
    ("run", "run", "{}"),
    ("consumption", "consumption [{unit}]", "{:.4f}"),
    ("consumption_soc_corrected", "SOC-corrected [{unit}]", "{:.4f}"),
    ("final_soc", "final SOC [-]", "{:.4f}"),
    ("apu_on_time_s", "APU on [s]", "{:.1f}"),
    ("apu_starts", "APU starts", "{}"),
    ("speed_error_rms_kmh", "speed error rms [km/h]", "{:.3f}"),
    ("speed_error_max_kmh", "max [km/h]", "{:.2f}"),
    ("time_outside_band_s", "outside +-2 km/h [s]", "{:.1f}"),
)
SHARE_COLUMNS = (
    ("cause", "cause", "{}"),
    ("delta", "delta [{unit}]", "{:+.4f}"),
    ("share_of_qss_percent", "of QSS [%]", "{:+.2f}"),
    ("delta_soc_corrected", "SOC-corrected delta [{unit}]", "{:+.4f}"),
    ("share_soc_corrected_percent", "of QSS [%] ", "{:+.2f}"),
)

def _with_units(row: dict, unit: str) -> dict:
    """JSON names with units for the consumption fields (:func:`ems.kpis.unit_suffix`)."""
    suffix = unit_suffix(unit)
    renamed = {}
    for key, value in row.items():
        if key == "consumption":
            key = f"consumption_{suffix}"
        elif key == "consumption_soc_corrected":
            key = f"consumption_soc_corrected_{suffix}"
        elif key in ("delta", "delta_soc_corrected"):
            key = f"{key}_{suffix}"
        renamed[key] = value
    return renamed


_json_safe = io_safety.json_safe


def cmd_compare_forward(args) -> int:
    from ems.forward.compare import compare_forward
    from ems.forward.params import DriverParams, dynamics_from_names

    if args.driver not in ("pi", "perfect"):
        raise EmsInputError(f"--driver must be pi or perfect, got {args.driver!r}",
                            parameter="--driver")
    if not (args.dt > 0 and math.isfinite(args.dt)):
        raise EmsInputError(f"must be a finite step > 0 s, got {args.dt}", parameter="--dt")
    check_soc(args.initial_soc)
    max_steps = limits.FORWARD_STEPS if args.max_steps is None else args.max_steps
    if max_steps < 1:
        raise EmsInputError(f"must be >= 1, got {max_steps}", parameter="--max-steps")
    if args.dynamics is not None and args.dynamics not in ("all", "none"):
        names = [n.strip() for n in args.dynamics.split(",")]
        if not all(names):
            # '' switched every dynamic off, as 'none' does, without a word.
            raise EmsInputError(f"empty name in {args.dynamics!r}; give comma-separated "
                                "names, all or none", parameter="--dynamics")
        twice = sorted({n for n in names if names.count(n) > 1})
        if twice:
            raise EmsInputError(f"{', '.join(twice)} given twice", parameter="--dynamics")
    dynamics = dynamics_from_names(args.dynamics)
    params = strategy_params(args)
    from ems.presets import load_vehicle
    vehicle, changes = vehicle_changes(load_vehicle(args.vehicle), args.set)
    cycle_name, cycle = cycle_of(args.vehicle, args.cycle, args.speed_unit)
    limits.check(cycle.duration_s / args.dt, max_steps,
                 what=f"the forward run ({cycle.duration_s:g} s at {args.dt:g} s)",
                 unit="steps", flag="--max-steps", hint="use a larger --dt")
    from ems.progress import Progress
    counter = None

    def run_started(label, i, n):
        # The forward runs take seconds each at a 10 ms step: a line as each one starts.
        nonlocal counter
        counter = counter or Progress(n, "runs", enabled=not args.json)
        if i:
            counter.advance()
        counter.start(f"{label} run")
    out = compare_forward(vehicle, cycle, args.strategy, dt_s=args.dt,
                          driver=DriverParams(perfect=args.driver == "perfect"),
                          dynamics=dynamics, initial_soc=args.initial_soc,
                          decompose=not args.no_decompose, progress=run_started, **params)
    if counter is not None:
        counter.advance()
    unit = out["unit"]
    payload = {key: value for key, value in out.items() if key not in ("runs", "shares")}
    payload["runs"] = [_with_units(r, unit) for r in out["runs"]]
    if "shares" in out:
        payload["shares"] = [_with_units(s, unit) for s in out["shares"]]
    if args.json:
        io_safety_inputs = io_safety.cli_inputs(args, cycle=cycle_name, set=changes or None,
                                                strategy=out["strategy"])
        print(io_safety.dumps_envelope("compare-forward", io_safety_inputs, payload))
        return 0
    fill = (lambda cols: [(k, h.format(unit=unit), f) for k, h, f in cols])
    print(f"{out['vehicle']} on {out['cycle']}, {out['strategy']}, forward step "
          f"{out['dt_s']:g} s")
    print(format_table(_json_safe(out["runs"]), fill(RUN_COLUMNS)))
    def percent(value):
        # 0/0 (a cycle on which the QSS run uses no fuel) is undefined, not "+nan %".
        return f"{value:+.2f} %" if value is not None and math.isfinite(value) else \
            "undefined (the QSS run's consumption is 0)"
    print(f"forward vs QSS: {percent(out['difference_percent'])} "
          f"({percent(out['difference_soc_corrected_percent'])} SOC-corrected)")
    if "shares" in out:
        print()
        print(format_table(_json_safe(out["shares"]), fill(SHARE_COLUMNS)))
    return 0


HELP = "quasi-static against forward-dynamic, difference by cause"


def add_commands(subparsers) -> None:
    """Register ``compare-forward`` (``ems.cli`` adds it lazily: :func:`add_compare_forward`)."""
    add_compare_forward(subparsers.add_parser("compare-forward", help=HELP))


def add_compare_forward(p) -> None:
    """Description and options of ``compare-forward`` on its parser ``p``."""
    p.description = ("Runs the quasi-static loop and the forward-dynamic model (PI driver, "
                     "vehicle speed as a state, genset ramp and inertia, APU start-up, fuel-cell "
                     "lag and compressor shutdown, causal supervisor) with the same vehicle, "
                     "cycle and supervisor; reports consumption, final SOC, APU on-time and "
                     "speed error side by side, and the difference by cause (each dynamic "
                     "switched off in turn).")
    p.add_argument("--vehicle", default="series_phev", help="preset or TOML (default series_phev)")
    p.add_argument("--cycle", default=None, help="cycle name or file (default: the vehicle's "
                   "default_cycle, else NEDC)")
    p.add_argument("--speed-unit", choices=list(SPEED_UNIT_COLUMNS), default=None,
                   help="unit of the speed in a cycle file: a QSS .mat's V_z (default m/s), "
                        "or instead of what a CSV's speed column name says")
    from ems.strategies import REGISTRY
    p.add_argument("--strategy", default=None, help=f"strategy: {', '.join(sorted(REGISTRY))} "
                   "(default per powertrain)")
    p.add_argument("--initial-soc", type=float, default=None, help="initial SOC [-]")
    p.add_argument("--param", action="append", metavar="NAME=VALUE",
                   help="strategy parameter (repeatable)")
    p.add_argument("--set", action="append", metavar="SECTION.FIELD=VALUE",
                   help="change a vehicle parameter, checked as in a vehicle file, e.g. --set "
                        "battery.capacity_ah=160 (repeatable)")
    p.add_argument("--dt", type=float, default=0.01, help="forward fine step [s] (default 0.01)")
    p.add_argument("--driver", default="pi", help="pi (default) or perfect (speed imposed)")
    p.add_argument("--dynamics", default="all",
                   help="all (default), none, or a comma list of genset_ramp, genset_inertia, "
                        "apu_start, fuel_cell_lag, compressor_limit, supervisor_preview")
    p.add_argument("--no-decompose", action="store_true", help="skip the decomposition runs")
    p.add_argument("--max-steps", type=int, default=None,
                   help=f"refuse a forward run of more fine steps (default "
                        f"{limits.FORWARD_STEPS})")
    p.add_argument("--json", action="store_true", help="print JSON instead of tables")
    p.set_defaults(func=cmd_compare_forward)
