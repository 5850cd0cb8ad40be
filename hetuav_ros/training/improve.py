"""Policy improvement by rollouts: the imitation teacher that is the policy itself, one step better.

At a decision of UAV u, the teacher takes the policy's ``k`` most probable legal actions
and, for each, forks the simulator, applies it, and lets every UAV finish the mission
with the policy's greedy choices (each UAV from its own observation window and LSTM
state, exactly as the decentralised mission would run). The action whose finished
mission has the best episode return (Equation 2 without CCT penalties: -T - W; the
``reward`` metric) is the label. Ties keep the more probable action, so where looking
ahead changes nothing the label is the policy's own greedy choice.

This is the rollout algorithm (Bertsekas, "Rollout algorithms for discrete
optimisation", 2013) with the greedy policy as base policy. Its cost improvement
property holds here: the greedy action is always a candidate and its forked mission is
exactly what greedy inference would do from there, so following the teacher at every
decision never ends worse than greedy inference from the same state
(``rollout_episode``; tested). Imitating it (``--bc-teacher rollout:k=3``, a planner
spec, see ``planners/spec.py``; a few
rounds with fresh labels from the current weights) is approximate policy iteration,
as in expert iteration (Anthony et al. 2017). Unlike a plan teacher, the labels are a
function of the state the policy is in, so they never go stale when the student leaves
a plan.

The teacher is centralised and looks into the simulator's deterministic future; it is
a training device only (and a yardstick: ``rollout_episode``), never what a UAV runs.
Cost: up to ``k`` full greedy missions per decision.
"""

from __future__ import annotations

import copy
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..core.config import SimConfig
from ..core.errors import InputError
from ..core.model import Instance
from ..core.observation import ObservationBuilder
from ..core.simulator import Simulator
from ..planners.base import OnlinePlanner
from ..planners.spec import FIELD, PlannerSpec, format_spec, parse_spec, planner_from_spec
from ..policy.features import collate
from ..policy.numpy_policy import NumpyPolicy

TEACHER_NAME = "rollout"


@dataclass(frozen=True)
class RolloutTeacher:
    """``rollout:k=K,min_prob=P,boost=B``: the policy's top ``k`` legal actions (those with
    probability >= ``min_prob``; the most probable one always) are each played out greedily
    to the end."""

    k: int = 3
    min_prob: float = 0.0
    boost: float = 1.0
    """Imitation weight of a label that differs from the policy's greedy choice (the few
    decisions where looking ahead helps; the others only repeat what the policy does)."""

    def __post_init__(self):
        if isinstance(self.k, bool) or not isinstance(self.k, (int, np.integer)) or self.k < 1:
            raise InputError("k", self.k, "the rollout teacher's k must be an integer >= 1")
        if isinstance(self.min_prob, bool) or not isinstance(self.min_prob, (int, float)) \
                or not 0.0 <= float(self.min_prob) < 1.0:
            raise InputError("min_prob", self.min_prob, "the rollout teacher's min_prob must be a number in [0, 1)")
        if isinstance(self.boost, bool) or not isinstance(self.boost, (int, float)) \
                or not 1.0 <= float(self.boost) < 1e6:
            raise InputError("boost", self.boost, "the rollout teacher's boost must be a number >= 1")

    def candidates(self, logits: np.ndarray, mask: np.ndarray) -> list[int]:
        """Legal actions, most probable first (ties: lower index, as ``argmax``), at most k."""
        lg = np.where(mask, logits, -np.inf)
        order = np.argsort(-lg, kind="stable")
        p = np.exp(lg - lg[order[0]])
        p /= p.sum()
        out = [int(order[0])]
        for a in order[1:self.k]:
            if mask[a] and p[a] >= self.min_prob and p[a] > 0.0:
                out.append(int(a))
        return out

    def choose(self, sim: Simulator, builders: list[ObservationBuilder], h: np.ndarray, c: np.ndarray,
               net: NumpyPolicy, logits: np.ndarray) -> tuple[int, dict[str, Any]]:
        """The label for the deciding UAV u of ``sim``.

        ``builders``: every UAV's observation builder, u's already holding this decision's
        frame; ``h``, ``c``: (n, d) LSTM states, u's row already AFTER this decision (the
        state its next decision starts from); ``logits``: this decision's. Nothing passed
        in is changed.
        """
        u = sim.deciding
        cands = self.candidates(logits, sim.mask(u))
        if len(cands) == 1:
            return cands[0], {"rollouts": 0, "changed": False}
        best, best_r = cands[0], -np.inf
        for a in cands:
            s = sim.fork()
            s.act(a)
            r = greedy_finish(s, [copy.copy(b) for b in builders], h.copy(), c.copy(), net)["reward"]
            if r > best_r:
                best, best_r = a, r
        return best, {"rollouts": len(cands), "changed": best != cands[0]}


def rollout_teacher(spec: str | PlannerSpec) -> RolloutTeacher | None:
    """The ``RolloutTeacher`` of the planner spec ``rollout[:k=K,min_prob=P,boost=B]``; None
    for a spec of another name (a planner teacher: ``planner_teacher``)."""
    spec = parse_spec(spec)
    if spec.name != TEACHER_NAME:
        return None
    if spec.inner is not None:
        raise InputError(FIELD, format_spec(spec), f"{TEACHER_NAME} wraps nothing: rollout:k=K,min_prob=P,boost=B")
    for key, value in spec.options.items():
        if key not in ("k", "min_prob", "boost"):
            raise InputError(key, value, "unknown option of the rollout teacher; known: k, min_prob, boost")
    return RolloutTeacher(**spec.options)


def planner_teacher(spec: str | PlannerSpec) -> OnlinePlanner:
    """The imitation teacher of a planner spec: an online planner (``greedy``, ``policy:...``,
    or an offline planner's plan followed under the online rules, ``online:ga:n_gen=10``,
    ``online:cache=DIR:ga:n_gen=10`` with a plan cache)."""
    planner = planner_from_spec(spec)
    if planner.kind != "online":
        text = format_spec(spec)
        raise InputError(FIELD, text, f"a teacher acts online: follow an offline planner's plan with online:{text}")
    return planner


def check_teacher(spec: str) -> None:
    """Fail now, with one line, on a teacher spec that ``rollout_teacher`` or
    ``planner_teacher`` would refuse later."""
    if rollout_teacher(spec) is None:
        planner_teacher(spec)


def greedy_step(sim: Simulator, builders: list[ObservationBuilder], h: np.ndarray, c: np.ndarray,
                net: NumpyPolicy) -> tuple[int, np.ndarray]:
    """Build the deciding UAV's frame, run the network, advance its LSTM row in place;
    return (greedy action, logits). Does not act."""
    u = sim.deciding
    obs = builders[u].build(sim.view(u))
    frame = net.cfg.frame(obs, u, sim.inst)
    logits, _, (h1, c1) = net.forward(collate([frame]), (h[u:u + 1], c[u:u + 1]))
    h[u], c[u] = h1[0], c1[0]
    return int(np.argmax(logits[0])), logits[0]


def greedy_finish(sim: Simulator, builders: list[ObservationBuilder], h: np.ndarray, c: np.ndarray,
                  net: NumpyPolicy) -> dict[str, Any]:
    """Play ``sim`` to its end with every UAV's greedy choice; the schedule's metrics.
    Advances ``sim``, ``builders`` and ``h``/``c`` (pass copies to keep yours)."""
    while not sim.done:
        a, _ = greedy_step(sim, builders, h, c, net)
        sim.act(a)
    return sim.schedule().metrics


def rollout_episode(instance: Instance, net: NumpyPolicy, seed: int = 0, teacher: RolloutTeacher | None = None,
                    config: SimConfig | None = None) -> tuple[dict[str, Any], dict[str, Any]]:
    """One mission with the teacher's action executed at every decision: (metrics, stats).

    The yardstick of what imitation of the teacher could reach; never worse than greedy
    inference of ``net`` on the same (unperturbed) episode."""
    teacher = teacher or RolloutTeacher()
    cfg = net.cfg
    if instance.d > cfg.d_max or instance.dim > cfg.dim_max:
        raise InputError("instance", f"d={instance.d}, dim={instance.dim}",
                         f"this policy handles d <= {cfg.d_max}, dim <= {cfg.dim_max}")
    t0 = time.perf_counter()
    sim = Simulator(instance, config or SimConfig(), seed=seed)
    builders = [ObservationBuilder(instance, cfg.window, cfg.time_scale) for _ in range(instance.n)]
    h, c = net.initial_state(instance.n)
    rollouts = changed = decisions = 0
    while not sim.done:
        _, logits = greedy_step(sim, builders, h, c, net)
        a, info = teacher.choose(sim, builders, h, c, net, logits)
        rollouts += info["rollouts"]
        changed += int(info["changed"])
        decisions += 1
        sim.act(a)
    stats = {"decisions": decisions, "rollouts": rollouts, "changed": changed,
             "seconds": time.perf_counter() - t0}
    return sim.schedule().metrics, stats
