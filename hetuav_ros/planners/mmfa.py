"""Max-Min Fairness baseline ``mmfa``: balance the UAVs' finishing times (paper 5.3).

Max-min fairness in load balancing: keep the largest load as small as possible, i.e.
serve first those with the least. Here a UAV's load is its projected finishing time
(planned ready time + flight home), and tasks are handed out one at a time:

1. For every uncommitted task j, a candidate coalition: the alive UAVs ordered by the
   finishing time they would have if they did j next (arrival at j + duration of j +
   flight home from j; ties: lowest id) are added in that order while they still bring a
   missing skill unit, until r_j is covered; then members made redundant are dropped,
   latest arrival first. The task starts when its last member arrives.
2. Of all candidates, the one committed is the one that leaves the fleet's largest
   projected finishing time smallest: key (fleet max after the commit, the coalition's own
   largest finishing time, planned start, task id), compared lexicographically. The
   second entry decides most steps, once the fleet max is set by a UAV the task does not
   involve: it hands the task to the UAVs that will finish soonest.
3. Commit (members advance to the task's end, at the task) and repeat until every task is
   committed: p steps, each over all open tasks.

Tasks are committed in one global order and appended to the members' sequences in that
order, so the plan cannot deadlock in the simulator's plan mode (see ``coalition``).
Deterministic: the seed is recorded in ``Plan.info`` only. No options.
"""

from __future__ import annotations

import time

import numpy as np

from ..core.model import Instance
from ..core.simulator import StartState
from .base import OfflinePlanner, Plan, register
from .coalition import CoalitionTimeline, check_seed


@register("mmfa")
class MaxMinFairnessPlanner(OfflinePlanner):
    """Hands each next task to the UAVs that finish soonest, minimising the largest finishing time."""

    name = "mmfa"

    def plan(self, instance: Instance, seed: int = 0, start: StartState | None = None) -> Plan:
        seed = check_seed(seed)
        t_begin = time.perf_counter()
        tl = CoalitionTimeline(instance, start)
        dur = instance.task_dur
        steps = 0
        while tl.todo:
            steps += 1
            finish_now = tl.finish_times()
            best = None
            for j in tl.todo:
                arr = tl.arrivals(j)
                back = tl.return_times(j)
                own_finish = arr + dur[j] + back          # (n,) inf for dead UAVs
                members = tl.greedy_coalition(j, own_finish)
                end = tl.start_of(j, members, arr) + float(dur[j])
                member_finish = end + back[members]
                others = np.delete(finish_now, members)
                others = others[~np.isnan(others)]
                fleet_max = max(float(member_finish.max()), float(others.max()) if others.size else tl.t0)
                key = (fleet_max, float(member_finish.max()), end - float(dur[j]), j)
                if best is None or key < best[0]:
                    best = (key, j, members)
            tl.commit(best[1], best[2])
        return tl.plan({"planner": "mmfa", "seed": seed, "steps": steps,
                        "solve_time": time.perf_counter() - t_begin})
