#!/usr/bin/env python3
"""The look-ahead planner's measurements (the loops live in ``hetuav_ros.bench.lookahead``).

    # decision cost, side by side: the policy's greedy decision, then the look-ahead's
    python3 scripts/bench_lookahead.py cost --scenario S2 --instances 0-9 \\
        --specs policy lookahead --out out/la-cost-S2
    # mean makespan and decision cost against budget (the policy first, as the reference), and a plot
    python3 scripts/bench_lookahead.py budget --scenarios S1 S2 --instances 0-9 \\
        --budgets 1 4 16 64 256 --out out/la-budget
    # ablation: the learned policy's share (same budget, same episodes)
    python3 scripts/bench_lookahead.py cost --scenario S2 --instances 0-9 --specs \\
        lookahead:budget=4,base=policy,prior=policy lookahead:budget=4,base=earliest,prior=uniform \\
        --out out/la-ablation

    # the budget plot of several budget runs together (e.g. scenarios run side by side)
    python3 scripts/bench_lookahead.py replot --results out/la-budget out/la-budget-S4 --out out/la-budget-all

    # base=policy: the others' LSTM states fresh in play-outs (what a node can do) against true
    python3 scripts/bench_lookahead.py states --scenario S1 --instances 0-9 --budget 4 --out out/la-states
    # box plots of several sweeps' results side by side
    python3 scripts/bench_lookahead.py boxes --results out/bench-lookahead/results.csv \\
        docs/results/bench-full/results.csv --planners lookahead dispatch ga --out out/la-boxes

``cost`` and ``budget`` write ``results.json`` and ``summary.md`` (with the machine line) into ``--out``;
``budget`` and ``replot`` also ``budget.png`` (the default budget marked).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from hetuav_ros.bench.lookahead import (budget_means, cost_table, others_state_cost, plot_budget, plot_comparison,
                                        run_specs, write_json)
from hetuav_ros.core.files import read_json
from hetuav_ros.bench.machine import machine_line
from hetuav_ros.core.atomic import write_text_atomic
from hetuav_ros.core.errors import HetuavError
from hetuav_ros.planners.lookahead import DEFAULT_BUDGET


def instance_range(text: str) -> list[int]:
    a, _, b = text.partition("-")
    try:
        lo, hi = int(a), int(b or a)
    except ValueError:
        raise argparse.ArgumentTypeError(f"--instances = {text!r}: expected K or K-L, e.g. 0-9") from None
    if not 0 <= lo <= hi <= 49:
        raise argparse.ArgumentTypeError(f"--instances = {text!r}: instances are 0..49, first <= last")
    return list(range(lo, hi + 1))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = ap.add_subparsers(dest="what", required=True)
    c = sub.add_parser("cost", help="CPU per decision and mean makespan of several specs, side by side")
    c.add_argument("--scenario", default="S2")
    c.add_argument("--specs", nargs="+", default=["policy", "lookahead"])
    b = sub.add_parser("budget", help="mean makespan of lookahead against its budget")
    b.add_argument("--scenarios", nargs="+", default=["S1", "S2"])
    b.add_argument("--budgets", nargs="+", type=int, default=[1, 4, 16, 64, 256])
    b.add_argument("--spec", default="lookahead", help="the spec whose budget varies (default lookahead)")
    b.add_argument("--reference", default="policy",
                   help="a spec run on the same episodes first, the cost ratios' denominator (default policy)")
    x = sub.add_parser("boxes", help="box plots per scenario of planners from several results.csv files")
    x.add_argument("--results", nargs="+", type=Path, required=True, help="hetuav bench results.csv files")
    x.add_argument("--planners", nargs="+", required=True, help="results.csv planner labels, in plot order")
    x.add_argument("--out", type=Path, required=True)
    r = sub.add_parser("replot", help="the budget plot of several budget runs' results.json together")
    r.add_argument("--results", nargs="+", type=Path, required=True, help="--out folders of budget runs")
    r.add_argument("--out", type=Path, required=True)
    o = sub.add_parser("states", help="base=policy with the others' LSTM states fresh (a node) against true")
    o.add_argument("--scenario", default="S1")
    o.add_argument("--budget", type=int, default=4)
    for p in (c, b, o):
        p.add_argument("--instances", type=instance_range, default=instance_range("0-9"))
        p.add_argument("--seed", type=int, default=0)
        p.add_argument("--out", type=Path, required=True)
    args = ap.parse_args(argv)

    def progress(line: str) -> None:
        print(line, file=sys.stderr, flush=True)

    head = f"Machine: {machine_line()}\n\nCommand: `python3 scripts/bench_lookahead.py {' '.join(argv or sys.argv[1:])}`\n\n"
    try:
        if args.what == "replot":
            rows = [row for d in args.results for row in read_json(d / "results.json", "results")]
            write_json(args.out / "results.json", rows)
            plot_budget(budget_means(rows), args.out / "budget.png", default=DEFAULT_BUDGET)
            print(f"wrote {args.out / 'budget.png'}")
            return 0
        if args.what == "boxes":
            for path in plot_comparison(args.results, args.planners, args.out):
                print(f"wrote {path}")
            return 0
        if args.what == "states":
            res = others_state_cost(args.scenario, args.instances, args.budget, args.seed, progress)
            write_json(args.out / "results.json", res)
            fresh, true = (sum(res[k]) / len(res[k]) for k in ("fresh", "true"))
            text = head + (f"{args.scenario}, instances {args.instances[0]}-{args.instances[-1]}, "
                           f"lookahead:budget={args.budget},base=policy,prior=policy: mean makespan "
                           f"{fresh:.2f} with the others' states fresh (a node), {true:.2f} with their true states")
        elif args.what == "cost":
            rows = [r.row() for r in run_specs(args.scenario, args.instances, args.specs, args.seed, progress)]
            write_json(args.out / "results.json", rows)
            text = head + f"{args.scenario}, instances {args.instances[0]}-{args.instances[-1]}:\n\n" + cost_table(rows)
        else:
            sep = "," if ":" in args.spec else ":"
            specs = [args.reference] + [f"{args.spec}{sep}budget={k}" for k in args.budgets]
            results, rows = {}, []
            for s in args.scenarios:
                runs = run_specs(s, args.instances, specs, args.seed, progress)
                results[s] = {k: float(sum(r.makespan) / len(r.makespan)) for k, r in zip(args.budgets, runs[1:])}
                rows += [{"scenario": s, **r.row()} for r in runs]
            write_json(args.out / "results.json", rows)
            plot_budget(results, args.out / "budget.png", default=DEFAULT_BUDGET)
            text = head + "\n\n".join(f"{s}:\n\n" + cost_table([r for r in rows if r["scenario"] == s])
                                      for s in args.scenarios)
        write_text_atomic(args.out / "summary.md", text + "\n")
        print(text)
    except HetuavError as e:
        print(f"bench_lookahead: error: {e}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
