"""What the order of simultaneous decisions costs the look-ahead (an experiment, not product code).

The simulator lets UAVs that are free at the same instant decide in a seeded random order
(``Simulator._free``). This script runs ``lookahead:budget=B`` on the first 20 S2 test-set
instances (seed 0) under one perturbation twice: with that order (``random``) and with the
order replaced, for the experiment only, by "nearest first" (``nearest``: the UAV with the
shortest flight to an open task it contributes to decides first; ties in the random order).
No UAV can know either order; the second is an oracle of what the order costs.

    .venv/bin/python docs/results/lookahead/decision-order/order.py '{"dynamic_rate": 0.3}' 8 OUT.json

Prints the mean makespan / success per order and the paired difference (2 standard errors).
"""

import json
import sys
from multiprocessing import Pool

import numpy as np

from hetuav_ros.core import simulator
from hetuav_ros.core.config import Perturbation
from hetuav_ros.core.metrics import compute_metrics
from hetuav_ros.core.states import FAILED, OPEN
from hetuav_ros.core.testsets import load_testset
from hetuav_ros.planners.episode import run_episode
from hetuav_ros.planners.lookahead import LookaheadPlanner

INSTANCES = 20


def nearest_first(self, uavs):
    """``Simulator._free`` with the seeded random order re-sorted by flight time to the nearest
    open task the UAV contributes to (the random order breaks ties)."""
    uavs = [u for u in dict.fromkeys(uavs) if self.state[u] != FAILED and u not in self._pending]
    if not uavs:
        return
    uavs = [uavs[i] for i in self._rng_order.permutation(len(uavs))]
    rem, open_ = self.task_remaining(), self.task_status == OPEN

    def flight(u):
        need = open_ & ((rem @ self.inst.uav_skills[u]) > 0)
        if not need.any():
            return np.inf
        return float(np.min(np.linalg.norm(self.inst.task_pos[need] - self._here(u), axis=1)) / self.inst.uav_speed[u])

    self._pending.extend(sorted(uavs, key=flight))


def run(job):
    k, order, pert, budget = job
    if order == "nearest":
        simulator.Simulator._free = nearest_first  # this worker process only (maxtasksperchild=1)
    inst = load_testset("S2", INSTANCES)[k]
    s = run_episode(inst, LookaheadPlanner(budget=budget), seed=0, perturbation=Perturbation(**pert))
    m = compute_metrics(inst, s)
    return {"instance": inst.name, "order": order, "makespan": m["makespan"], "success_rate": m["success_rate"],
            "rollbacks": s.outcome["rollbacks"]}


def main():
    pert, budget, out = json.loads(sys.argv[1]), int(sys.argv[2]), sys.argv[3]
    jobs = [(k, order, pert, budget) for order in ("random", "nearest") for k in range(INSTANCES)]
    with Pool(2, maxtasksperchild=1) as pool:
        rows = pool.map(run, jobs, chunksize=1)
    by = {o: [r for r in rows if r["order"] == o] for o in ("random", "nearest")}
    for o, rs in by.items():
        print(o, "makespan %.2f success %.3f rollbacks %.1f" % tuple(
            np.mean([r[f] for r in rs]) for f in ("makespan", "success_rate", "rollbacks")))
    d = np.array([b["makespan"] - a["makespan"] for a, b in zip(by["random"], by["nearest"])])
    print("nearest - random: %.2f +- %.2f (2 se)" % (d.mean(), 2 * d.std(ddof=1) / np.sqrt(d.size)))
    with open(out, "w") as f:
        json.dump({"perturbation": pert, "planner": f"lookahead:budget={budget}", "runs": rows}, f, indent=1)


if __name__ == "__main__":
    main()
