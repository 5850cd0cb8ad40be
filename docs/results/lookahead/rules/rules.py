"""What the online rules and the UAVs' separate residual plans cost the look-ahead under
perturbations (an experiment, not product code).

Runs ``lookahead:budget=B`` on the first 20 S2 test-set instances (seed 0) under one
perturbation, in up to four variants:

- ``online``: the product as it is (online rules: a UAV may only take a task it contributes
  to and goes home only when no open task needs it; each UAV re-plans the residual mission
  from its own view at its first decision after an event);
- ``plan``: the world and the look-ahead's model in plan mode (any open task legal, home
  always legal, idle UAVs woken only at re-plan points: GA-with-re-planning's rules);
- ``online+shared`` / ``plan+shared``: as above, and every UAV re-plans from one residual
  state, that of the first decision after the latest re-plan point, also the UAVs that were
  executing then and decide later (an oracle for this experiment: a node would have to
  record that state from what it heard at the event).

    .venv/bin/python docs/results/lookahead/rules/rules.py '{"dynamic_rate": 0.3}' 1 online,plan+shared OUT.json

Prints per variant the mean makespan and success, and the paired difference to
GA-with-re-planning's runs in docs/results/robustness/results.csv (2 standard errors).
"""

import csv
import json
import sys
from multiprocessing import Pool
from pathlib import Path

import numpy as np

from hetuav_ros.core import simulator
from hetuav_ros.core.config import Perturbation, SimConfig
from hetuav_ros.core.metrics import compute_metrics
from hetuav_ros.core.testsets import load_testset
from hetuav_ros.planners import lookahead
from hetuav_ros.planners.episode import run_episode
from hetuav_ros.planners.replan import residual_start

INSTANCES = 20
GA = "ga:n_gen=10,pop_size=50"
_SHARED: dict = {}


def _replan_point(self, freed, _orig=simulator.Simulator._replan_point):
    _orig(self, freed)
    _SHARED["state"] = None  # taken from the first view after it


def _shared_start(view):
    if "state" in _SHARED and _SHARED["state"] is None:
        _SHARED["state"] = residual_start(view)
    return _SHARED.get("state") or residual_start(view)


def run(job):
    k, variant, pert, budget = job
    if variant.endswith("+shared"):  # this worker process only (maxtasksperchild=1)
        simulator.Simulator._replan_point = _replan_point
        lookahead.residual_start = _shared_start
    inst = load_testset("S2", INSTANCES)[k]
    planner = lookahead.LookaheadPlanner(budget=budget)
    config = SimConfig()
    if variant.startswith("plan"):
        config = SimConfig(plan_mode=True)
        planner.config = config  # the model plays by the world's rules
    s = run_episode(inst, planner, seed=0, config=config, perturbation=Perturbation(**pert))
    m = compute_metrics(inst, s)
    return {"instance": inst.name, "variant": variant, "makespan": m["makespan"], "success_rate": m["success_rate"],
            "rollbacks": s.outcome["rollbacks"]}


def ga_runs(pert):
    path = Path(__file__).resolve().parents[2] / "robustness" / "results.csv"
    level = {k: float(pert.get(k, 0.0)) for k in ("failure_prob", "param_variation", "dynamic_rate")}
    return {r["instance"]: (float(r["makespan"]), float(r["success_rate"])) for r in csv.DictReader(path.open())
            if r["planner"] == GA and r["scenario"] == "S2" and all(float(r[k]) == v for k, v in level.items())}


def main():
    pert, budget, variants, out = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3].split(","), sys.argv[4]
    jobs = [(k, v, pert, budget) for v in variants for k in range(INSTANCES)]
    with Pool(2, maxtasksperchild=1) as pool:
        rows = pool.map(run, jobs, chunksize=1)
    ga = ga_runs(pert)
    summary = {}
    for v in variants:
        mine = [r for r in rows if r["variant"] == v]
        d = np.array([r["makespan"] - ga[r["instance"]][0] for r in mine])
        summary[v] = {"makespan": float(np.mean([r["makespan"] for r in mine])),
                      "success_rate": float(np.mean([r["success_rate"] for r in mine])),
                      "minus_ga": float(d.mean()), "two_se": float(2 * d.std(ddof=1) / np.sqrt(d.size))}
        s = summary[v]
        print(f"{v}: makespan {s['makespan']:.2f}, success {s['success_rate']:.3f}, "
              f"minus GA-with-re-planning {s['minus_ga']:+.2f} +- {s['two_se']:.2f}")
    print(f"GA-with-re-planning: makespan {np.mean([m for m, _ in ga.values()]):.2f}, "
          f"success {np.mean([s for _, s in ga.values()]):.3f}")
    Path(out).write_text(json.dumps({"perturbation": pert, "budget": budget, "summary": summary, "runs": rows},
                                    indent=1) + "\n")


if __name__ == "__main__":
    main()
