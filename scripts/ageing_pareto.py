"""Fuel against battery ageing: the DP Pareto front and ageing-aware ECMS / A-ECMS.

Sweeps the ageing weight w of the objective fuel + w x ageing (ems.objective) on one
vehicle and cycle (ems.pareto.pareto_front), prints the points, writes them as JSON
(keys with units) and draws the front.

Run: ``python scripts/ageing_pareto.py [--vehicle series_phev] [--cycle NEDC]
[--weights 0,3,10,30,100] [--out ageing-pareto]``.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--vehicle", default="series_phev")
    p.add_argument("--cycle", default="NEDC")
    p.add_argument("--weights", default="0,3,10,30,100",
                   help="comma-separated ageing weights w >= 0")
    p.add_argument("--strategies", default="ecms,aecms")
    p.add_argument("--out", default="ageing-pareto", help="output folder")
    p.add_argument("--figure", help="also save the plot here (docs/ageing_pareto.png)")
    args = p.parse_args(argv)
    from ems.errors import EmsInputError
    from ems.pareto import pareto_front, plot_pareto
    try:
        weights = [float(w) for w in args.weights.split(",")]
    except ValueError:
        print(f"error: --weights must be numbers, got {args.weights!r}", file=sys.stderr)
        return 2
    try:
        points = pareto_front(args.vehicle, args.cycle, weights,
                              strategies=tuple(args.strategies.split(",")),
                              progress=lambda s: print(s, file=sys.stderr))
    except EmsInputError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "pareto.json").write_text(json.dumps(points, indent=1))
    fig = plot_pareto(points, title=f"{args.vehicle} on {args.cycle}")
    fig.savefig(out / "pareto.png", dpi=120)
    if args.figure:
        fig.savefig(args.figure, dpi=120)
    print(f"{'source':8} {'w':>6} {'fuel [kg]':>10} {'loss [%]':>10} {'final SOC':>9} "
          f"{'J [kg]':>9} {'gap J [%]':>9}")
    for q in points:
        gap = q.get("gap_percent")
        print(f"{q['source']:8} {q['ageing_weight']:6g} {q['fuel_kg']:10.4f} "
              f"{q['battery_capacity_loss_percent']:10.3e} {q['final_soc']:9.4f} "
              f"{q['objective_kg']:9.4f} {'-' if gap is None else f'{gap:+.2f}':>9}")
    print(f"written: {out / 'pareto.json'}, {out / 'pareto.png'}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
