"""The ``ems`` command line.

Every command has ``--help``; every command that computes something prints a
table, or with ``--json`` the same fields as JSON (field names carry units).
User mistakes (an unknown cycle, a malformed file) end with a one-line
message naming the problem and exit status 2, never a traceback.
"""

from __future__ import annotations

import argparse
import json
import sys
from typing import Callable, Sequence

from ems.errors import EmsInputError

# Table columns: (JSON field, header with unit, format).
CYCLE_COLUMNS = (
    ("name", "cycle", "{}"),
    ("duration_s", "duration [s]", "{:.0f}"),
    ("distance_km", "distance [km]", "{:.3f}"),
    ("max_speed_kmh", "max speed [km/h]", "{:.1f}"),
    ("mean_speed_kmh", "mean speed [km/h]", "{:.1f}"),
)


def format_table(rows: Sequence[dict], columns) -> str:
    """Plain-text table of ``rows`` with the given (field, header, format) columns."""
    cells = [[header for _, header, _ in columns]]
    for row in rows:
        cells.append([fmt.format(row[key]) if row.get(key) is not None else "-"
                      for key, _, fmt in columns])
    widths = [max(len(r[i]) for r in cells) for i in range(len(columns))]
    lines = []
    for j, row in enumerate(cells):
        lines.append("  ".join(c.ljust(w) if i == 0 else c.rjust(w)
                               for i, (c, w) in enumerate(zip(row, widths))))
        if j == 0:
            lines.append("  ".join("-" * w for w in widths))
    return "\n".join(lines)


def _emit(args, rows, columns, payload=None):
    if args.json:
        print(json.dumps(payload if payload is not None else rows, indent=2))
    else:
        print(format_table(rows, columns))


# ----------------------------------------------------------------- commands
def cmd_cycles(args) -> int:
    from ems import cycles

    if args.action == "show":
        if not args.name:
            raise EmsInputError("'ems cycles show' needs a cycle name or CSV path",
                                parameter="name")
        cycle = cycles.load(args.name)
        info = cycle.summary()
        info["provenance"] = dict(cycle.provenance)
        info["phases"] = [{"phase": p, "start_s": a, "end_s": b} for p, a, b in cycle.phases()]
        if args.plot:
            from ems.plotting import plot_cycle
            plot_cycle(cycle, args.plot)
            info["plot"] = str(args.plot)
        if args.json:
            print(json.dumps(info, indent=2))
        else:
            print(format_table([info], CYCLE_COLUMNS))
            for key, value in cycle.provenance.items():
                print(f"{key}: {value}")
            for p in info["phases"]:
                print(f"phase {p['phase']}: {p['start_s']:.0f}-{p['end_s']:.0f} s")
            if args.plot:
                print(f"plot written to {args.plot}")
        return 0
    rows = [cycles.load(name).summary() for name in cycles.available()]
    _emit(args, rows, CYCLE_COLUMNS)
    return 0


# ------------------------------------------------------------------- parser
def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ems",
        description="Energy management of hybrid and fuel-cell vehicles: drive cycles, "
                    "quasi-static plant, supervisors and the DP bound.")
    from ems import __version__
    parser.add_argument("--version", action="version", version=f"ems {__version__}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")

    p = sub.add_parser("cycles", help="list the bundled drive cycles, or show one",
                       description="Without arguments: list the bundled drive cycles with "
                                   "duration, distance, maximum and mean speed. "
                                   "'ems cycles show NAME' shows one (a CSV or QSS .mat path "
                                   "works wherever a name does).")
    p.add_argument("action", nargs="?", choices=["list", "show"], default="list",
                   help="list (default) or show")
    p.add_argument("name", nargs="?", help="cycle name, alias (UDC, WLTC, ...) or file path")
    p.add_argument("--plot", metavar="FILE.png", help="write a plot of speed and gear")
    p.add_argument("--json", action="store_true", help="print JSON instead of a table")
    p.set_defaults(func=cmd_cycles)
    return parser




def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 0
    try:
        return int(args.func(args) or 0)
    except EmsInputError as exc:
        print(f"ems {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":
    raise SystemExit(main())
