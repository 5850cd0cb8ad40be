#!/usr/bin/env python3
"""Parameter sensitivity (paper section 5.2) of the policy: one result file, table and plot per parameter.

    # CCT alpha or beta of the simulator, at inference with the shipped policy, S1-S4:
    .venv/bin/python scripts/bench_sensitivity.py sim --param alpha --values 0.5,1,1.5,2,3 \\
        --out docs/results/sensitivity/cct_alpha
    # the table and plot again from the JSON file:
    .venv/bin/python scripts/bench_sensitivity.py report --out docs/results/sensitivity/cct_alpha --label "CCT alpha"
    # the observation window L at inference (same weights):
    .venv/bin/python scripts/bench_sensitivity.py window --values 3,6,9 --out docs/results/sensitivity/window
    # a training setting: one trained policy per value (scripts/train_sensitivity.sh trains them):
    .venv/bin/python scripts/bench_sensitivity.py trained --param clip_coef --reference 0.2 \\
        --run 0.1=runs/sens_clip_0.1/policy.npz --run 0.2=runs/sens_default/policy.npz ... \\
        --out docs/results/sensitivity/clip

Greedy inference on the first --instances instances of each fixed test set, every schedule
validated. Writes <out>.json (every instance's metrics; cells already there are not run
again), <out>.md (the table) and <out>.png (makespan against the value). The loops live in
hetuav_ros/bench/sensitivity.py.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from hetuav_ros.bench import sensitivity  # noqa: E402


def _floats(text: str) -> list[float]:
    return [float(x) for x in text.split(",") if x.strip()]


def _run(text: str) -> tuple[float, str]:
    value, sep, path = text.partition("=")
    if not sep or not path:
        raise argparse.ArgumentTypeError(f"{text!r}: expected VALUE=POLICY_FILE")
    return float(value), path


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    sub = ap.add_subparsers(dest="kind", required=True)
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--instances", type=int, default=50, help="first N instances of each test set")
    common.add_argument("--seed", type=int, default=0, help="episode seed")
    common.add_argument("--out", required=True, help="output stem: <out>.json, <out>.md, <out>.png")
    common.add_argument("--label", default=None, help="the parameter's name in the table and plot")
    common.add_argument("--note", default="", help="a line written under the table")
    s = sub.add_parser("sim", parents=[common], help="a simulator setting (CCT alpha, beta) at inference")
    s.add_argument("--param", required=True, choices=sensitivity.SIM_PARAMS)
    s.add_argument("--values", type=_floats, required=True, help="comma separated")
    s.add_argument("--scenarios", default="S1,S2,S3,S4")
    s.add_argument("--policy", default=None, help="policy file (default: the shipped one)")
    w = sub.add_parser("window", parents=[common], help="the observation window L at inference")
    w.add_argument("--values", type=_floats, required=True, help="comma separated")
    w.add_argument("--scenarios", default="S1,S2,S3,S4")
    w.add_argument("--policy", default=None, help="policy file (default: the shipped one)")
    t = sub.add_parser("trained", parents=[common], help="a training setting: one trained policy per value")
    t.add_argument("--param", required=True, help="the TrainConfig field varied (a name for the results)")
    t.add_argument("--reference", type=float, required=True, help="the default value (differences are to it)")
    t.add_argument("--run", type=_run, action="append", required=True, help="VALUE=POLICY_FILE, repeated")
    t.add_argument("--scenario", default="S1")
    r = sub.add_parser("report", help="the table and plot again from <out>.json (nothing is run)")
    r.add_argument("--out", required=True, help="output stem: reads <out>.json, writes <out>.md, <out>.png")
    r.add_argument("--label", default=None, help="the parameter's name in the table and plot")
    r.add_argument("--note", default="", help="a line written under the table")
    args = ap.parse_args(argv)
    if args.kind == "report":
        res = sensitivity.load(Path(args.out).with_suffix(".json"))
        sensitivity.write_report(res, args.out, args.label, args.note)
        print(sensitivity.markdown(res, args.label))
        return 0
    if not 1 <= args.instances <= 50:
        ap.error(f"--instances {args.instances}: must be in 1..50")
    json_path = Path(args.out).with_suffix(".json")
    if args.kind == "sim":
        res = sensitivity.sim_cells(json_path, args.param, args.values, args.scenarios.split(","), args.instances,
                                    args.policy, args.seed)
    elif args.kind == "window":
        res = sensitivity.window_cells(json_path, [int(v) for v in args.values], args.scenarios.split(","),
                                       args.instances, args.policy, args.seed)
    else:
        res = sensitivity.policy_cells(json_path, args.param, args.reference, args.run, args.scenario,
                                       args.instances, args.seed)
    sensitivity.write_report(res, args.out, args.label, args.note)
    print(sensitivity.markdown(res, args.label))
    return 0


if __name__ == "__main__":
    sys.exit(main())
