"""The honest-verdict hidden-effect suite at full size (issue 13): rates with 95 % intervals.

Truth from the forward-dynamic model (PI driver, dynamics on; ``ems.forward``)
where it can express the effect, two-effect look-alike pairs, effects the
library does not have, broken files and clean runs, then the battery-sensor
and battery candidates of issue 13 item 4 (current gain, charging resistance,
OCV hysteresis) and the coast-down road load on battery vehicles, alone and
with their look-alikes (``ems.diagnosis.suite.honest_cases``). Prints one line per case and the
Markdown table of ``docs/diagnosis.md``; ``--json FILE`` keeps the rows.

    PYTHONPATH=. python benchmarks/bench_diagnosis_honest.py [--seed 2026] [--json rows.json]

The test suite runs the fixed subset ``honest_cases(size="test")`` only.
"""

import argparse
import json
import time

from ems.diagnosis.suite import (honest_cases, honest_summary, run_honest_suite,
                                 score_outcome)


def _pct(r):
    return (f"{r['count']} / {r['of']} ({100 * r['fraction']:.0f} %; 95 % CI "
            f"{100 * r['ci95_low']:.0f}-{100 * r['ci95_high']:.0f} %)")


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--size", default="full", choices=["full", "test"])
    ap.add_argument("--json", help="write the rows here")
    ap.add_argument("--rescore", help="summarise rows written by --json instead of running")
    ap.add_argument("--reuse", help="rows (--json) of an earlier run of the same seed: re-run "
                    "only the cases whose row is 'indistinguishable' (a follow-up run may "
                    "apply) or whose generator changed, take the other rows as they are "
                    "(valid only when the code changes leave those cases' path unchanged)")
    ap.add_argument("--follow-up", action="store_true",
                    help="drive the follow-up run an 'indistinguishable' verdict names and "
                         "diagnose both runs together (ems.diagnosis.experiments)")
    args = ap.parse_args()
    t0 = time.perf_counter()

    def show(r):
        print(f"{r['score']:11s} {r['outcome']:17s} {r['label'][:48]:48s} {r['setting']:11s} "
              f"{r['generator']:7s} named={','.join(r['named']) or '-'} "
              f"follow-up={','.join(r.get('follow_up_runs', [])) or '-'} "
              f"nominal={r['nominal_held_out_cost']:.3g} left={r['final_held_out_cost']:.3g}",
              flush=True)
    ap_rows = None
    if args.rescore:
        with open(args.rescore) as fh:
            ap_rows = json.load(fh)
    if ap_rows:
        for r in ap_rows:
            allowed = r.get("allowed")
            if allowed is None:  # rows written before the field existed
                allowed = ["apu_ramp"] if r["generator"] == "forward" and \
                    r["setting"].startswith("fc") else []
            r["score"] = score_outcome(set(r["expect"]), set(r["named"]), set(r["truth"]),
                                       r["outcome"], set(allowed))
    case_list = honest_cases(seed=args.seed, size=args.size)
    if args.reuse and not ap_rows:
        import tempfile
        from pathlib import Path

        from ems.diagnosis.suite import run_honest_case
        with open(args.reuse) as fh:
            old = json.load(fh)
        assert len(old) == len(case_list), "--reuse rows of another case list"
        ap_rows, rerun = [], 0
        with tempfile.TemporaryDirectory() as tmp:
            for case, r in zip(case_list, old):
                assert (r["label"], r["setting"]) == (case.label, case.setting), r["label"]
                if r["outcome"] == "indistinguishable" or r["generator"] != case.generator:
                    r = run_honest_case(case, Path(tmp), follow_up=args.follow_up)
                    rerun += 1
                r.setdefault("follow_up_runs", [])
                ap_rows.append(r)
                show(r)
        print(f"re-ran {rerun} of {len(case_list)} cases; the others from {args.reuse}")
    rows = ap_rows or run_honest_suite(case_list, progress=show, follow_up=args.follow_up)
    s = honest_summary(rows)
    if any(r.get("follow_up_runs") for r in rows):
        # The same cases scored on the single run's answer (before any follow-up run).
        single = [{**r, "score": r.get("single_run_score", r["score"]),
                   "outcome": r.get("single_run_outcome", r["outcome"])} for r in rows]
        s1 = honest_summary(single)
        print(f"\nsingle run only: top-1 {_pct(s1['correct_top1'])}; wrong "
              f"{_pct(s1['wrong_cause_named'])}; false alarms {_pct(s1['false_alarm_clean'])}")
        print(f"with follow-up runs ({sum(bool(r.get('follow_up_runs')) for r in rows)} cases "
              f"drove one):")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(rows, fh, indent=1, default=str)
    print()
    print("| target | measured |")
    print("|---|---|")
    print(f"| correct top-1 (or 'unexplained' outside the library) >= 90 % | "
          f"{_pct(s['correct_top1'])} |")
    print(f"| (of which exactly right; both effects of a pair named) | "
          f"{_pct(s['exactly_right'])}; {_pct(s['both_of_pair_named'])} |")
    print(f"| honestly undecided (look-alikes, or unexplained) | "
          f"{_pct(s['honestly_undecided'])} |")
    print(f"| wrong cause named significant <= 3 % | {_pct(s['wrong_cause_named'])} |")
    print(f"| false alarms on clean runs <= 5 % | {_pct(s['false_alarm_clean'])} |")
    print(f"| identifiable parameters within 10 % | {_pct(s['parameters_within_10_percent'])} |")
    print()
    print("| case | setting | truth | outcome | named | score | single run (follow-up) |")
    print("|---|---|---|---|---|---|---|")
    for r in rows:
        fu = (f"{r['single_run_outcome']}, {r['single_run_score']} "
              f"(+ {', '.join(r['follow_up_runs'])})" if r.get("follow_up_runs") else "-")
        print(f"| {r['label']} | {r['setting']} ({r['generator']}) | "
              f"{', '.join(r['truth']) or '-'} | {r['outcome']} | "
              f"{' + '.join(r['named']) or '-'} | {r['score']} | {fu} |")
    # Per effect: every case the effect is hidden in (alone or in a pair), top-1 counts.
    print()
    print("| hidden effect | cases | top-1, single run | top-1, with follow-up | wrong |")
    print("|---|---|---|---|---|")
    per = {}
    for r in rows:
        if not r["expect"] or r["expect"] == ["data_problem"]:
            continue
        for name in r["truth"]:
            e = per.setdefault(name, [0, 0, 0, 0])
            e[0] += 1
            e[1] += r.get("single_run_score", r["score"]) in ("correct", "partial")
            e[2] += r["score"] in ("correct", "partial")
            e[3] += r["score"] == "wrong"
    for name in sorted(per):
        n, a, b, w = per[name]
        print(f"| {name} | {n} | {a} | {b} | {w} |")
    print(f"\n{len(rows)} cases, {time.perf_counter() - t0:.0f} s wall (diagnosis "
          f"{s['wall_s']:.0f} s)")


if __name__ == "__main__":
    main()
