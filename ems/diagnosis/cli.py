"""``ems diagnose`` and ``ems synth``: registered by :func:`add_commands` in ``ems.cli``."""

from __future__ import annotations

import json

from ems.errors import EmsInputError

RANK_COLUMNS = (
    ("rank", "rank", "{}"),
    ("candidate", "candidate", "{}"),
    ("parameters", "fitted parameters", "{}"),
    ("held_out_gain_percent", "held-out gain [%]", "{:.1f}"),
    ("delta_bic", "dBIC [-]", "{:.1f}"),
    ("fit_time_s", "fit [s]", "{:.2f}"),
)
SYNTH_COLUMNS = (
    ("file", "file", "{}"),
    ("vehicle", "vehicle", "{}"),
    ("cycle", "cycle", "{}"),
    ("samples", "samples", "{}"),
    ("duration_s", "duration [s]", "{:.0f}"),
    ("effect", "effect", "{}"),
)


def cmd_diagnose(args) -> int:
    from ems.cli import format_table
    from ems.diagnosis.fitting import diagnose
    from ems.diagnosis.measured import read_measured
    from ems.diagnosis.replay import ReplayModel
    from ems.diagnosis.report import write_report
    from ems.presets import load_vehicle

    data = read_measured(args.measured)
    if args.impose:
        data.meta["impose"] = args.impose
        if args.impose != "none" and args.impose not in data.signals:
            raise EmsInputError(f"--impose {args.impose}: the file has no such column",
                                source=args.measured, parameter="--impose")
    source = args.vehicle or data.meta.get("vehicle")
    if not source:
        raise EmsInputError("no vehicle: give --vehicle or a 'vehicle' header line",
                            source=args.measured, parameter="--vehicle")
    vehicle = load_vehicle(source)
    candidates = None
    if args.candidates:
        from ems.diagnosis.candidates import CANDIDATES
        candidates = [c.strip() for c in args.candidates.split(",") if c.strip()]
        for c in candidates:
            if c not in CANDIDATES:
                raise EmsInputError(f"unknown candidate '{c}'; known: {', '.join(CANDIDATES)}",
                                    parameter="--candidates")
    if args.max_effects < 1:
        raise EmsInputError("--max-effects must be >= 1", parameter="--max-effects")
    model = ReplayModel(vehicle, data, initial_soc=args.initial_soc)
    diag = diagnose(model, candidates=candidates, max_effects=args.max_effects)
    summary = write_report(diag, args.report, vehicle_source=source)
    if args.json:
        from ems.diagnosis.report import _jsonable
        print(json.dumps(_jsonable(summary), indent=2))
        return 0
    rows = [{"rank": i, "candidate": r["candidate"],
             "parameters": ", ".join(f"{k}={v:.4g}" for k, v in r["parameters"].items()) or "-",
             "held_out_gain_percent": 100 * r["held_out_gain"], "delta_bic": r["delta_bic"],
             "fit_time_s": r["fit_time_s"]} for i, r in enumerate(summary["ranking"], 1)]
    for q in summary["data_quality"]:
        print(f"data: {q['message']}")
    print(format_table(rows, RANK_COLUMNS))
    print(f"\n{summary['verdict']}")
    if "winner" in summary:
        for p in summary["winner"]["parameters"]:
            std = f" +- {p['std']:.3g}" if p["std"] is not None else ""
            print(f"  {p['name']} = {p['value']:.5g}{std}")
    print(f"report written to {args.report} ({', '.join(sorted(summary['files']))}); "
          f"{summary['runtime_s']:.1f} s")
    return 0


def cmd_synth(args) -> int:
    from ems.cli import format_table
    from ems.diagnosis.synth import parse_effects, synthesize
    from ems.presets import load_vehicle

    vehicle = load_vehicle(args.vehicle)
    effects = parse_effects(args.effect)
    from ems.cycles import load as load_cycle
    cycle = load_cycle(args.cycle)
    if args.duration_s is not None:
        if not args.duration_s > 0:
            raise EmsInputError("--duration-s must be > 0", parameter="--duration-s")
        cycle = cycle.repeat_until(args.duration_s)
    run = synthesize(vehicle, cycle, effects, noise=args.noise, seed=args.seed,
                     sample_time_s=args.sample_time_s, initial_soc=args.initial_soc,
                     ambient_temp_c=args.ambient_temp_c, apu_power_w=args.apu_power_w)
    run.meta["vehicle"] = args.vehicle
    run.write(args.output)
    row = {"file": args.output, "vehicle": args.vehicle, "cycle": cycle.name,
           "samples": int(run.time_s.size), "duration_s": float(run.time_s[-1]),
           "effect": run.meta["effect"], "truth": run.truth}
    if args.json:
        print(json.dumps(row, indent=2))
    else:
        print(format_table([row], SYNTH_COLUMNS))
    return 0


def add_commands(sub) -> None:
    """Register ``diagnose`` and ``synth`` on the ``ems`` subparsers."""
    p = sub.add_parser(
        "diagnose", help="compare a measured run with the model, name the cause, extend the model",
        description="Replays a measured CSV (docs/measured-data.md) through the model, fits "
                    "every applicable candidate effect (docs/diagnosis.md), ranks them on "
                    "held-out time blocks and by BIC, and writes report.md, report.json, "
                    "plots and the extended vehicle TOML to --report.")
    p.add_argument("--measured", required=True, help="measured-data CSV")
    p.add_argument("--vehicle", help="preset name or TOML path (default: the file's header)")
    p.add_argument("--report", default="diagnosis-report", help="output folder "
                   "(default diagnosis-report)")
    p.add_argument("--impose", help="column imposed as the APU input (fc_power_w, "
                   "apu_power_w, fc_command_w, apu_command_w) or 'none'")
    p.add_argument("--initial-soc", type=float, default=None, help="initial SOC [-]")
    p.add_argument("--candidates", help="comma-separated candidates (default: all)")
    p.add_argument("--max-effects", type=int, default=2,
                   help="effects selected at most (greedy forward selection; default 2)")
    p.add_argument("--json", action="store_true", help="print the report JSON")
    p.set_defaults(func=cmd_diagnose)

    p = sub.add_parser(
        "synth", help="write synthetic measured data with a hidden effect",
        description="Simulates the vehicle at a finer step with the effect's dynamics, adds "
                    "sensor noise, quantisation and sample-time jitter, and writes a measured-"
                    "data CSV. Effects: the candidate names of 'ems diagnose' with parameters, "
                    "e.g. --effect battery_rc:r1=0.016,c1=25000.")
    p.add_argument("--vehicle", default="han_agv", help="preset or TOML (default han_agv)")
    p.add_argument("--cycle", default="AGV", help="cycle name or file (default AGV)")
    p.add_argument("--effect", action="append", metavar="NAME:p=v,...",
                   help="hidden effect (repeatable); none: the model's own physics")
    p.add_argument("--noise", default="default", choices=["default", "none"],
                   help="sensor noise, quantisation and jitter (default) or none")
    p.add_argument("--seed", type=int, default=0, help="random seed (default 0)")
    p.add_argument("--sample-time-s", type=float, default=1.0, help="logging interval [s]")
    p.add_argument("--duration-s", type=float, default=None,
                   help="repeat the cycle to this duration [s]")
    p.add_argument("--initial-soc", type=float, default=None, help="initial SOC [-]")
    p.add_argument("--ambient-temp-c", type=float, default=25.0,
                   help="ambient temperature [degC] (default 25)")
    p.add_argument("--apu-power-w", type=float, default=None,
                   help="APU power command [W] (fuel cell: fixed power, default 6000)")
    p.add_argument("-o", "--output", required=True, help="CSV to write")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_synth)
