"""Rollout collection for PPO (torch-free: worker processes never import torch).

A ``RolloutWorker`` runs ``envs`` episodes of the PettingZoo env (``training/env.py``) in
lockstep and batches the forward pass over the UAVs deciding in them (one row each) on
the numpy twin of the network. Each episode picks a scenario from the mix and a
training seed below ``TRAINING_SEED_LIMIT`` (never a test-set seed, SP's included); its
instance is ``generate_scenario(scenario, seed)``, in the scenario's fleet family or in
``fleet`` when one is given (``generator.FLEETS``).

What is recorded, per episode and per UAV, at each of that UAV's decisions: the network
input (``features.Frame``), the LSTM state (h, c) BEFORE the decision (so the learner can
re-run any stretch of the sequence from its stored initial state), the action, its
log-probability, the critic's value, and the reward credited to that decision: the
rollback penalties that followed it (CCT) and, on the UAV's last decision, the episode
reward R = -T - W (Equation 2). Rewards are exactly the env's (``last()`` gives what an
agent earned since its previous action).

``teacher="rollout:k=3"`` labels each decision with the current policy improved by
look-ahead (``improve.RolloutTeacher``: its top-k actions each played out greedily to the
end, the best kept), for approximate policy iteration.

``teacher="greedy"`` takes the greedy planner's actions instead (imitation warm start);
``teacher="online:ga:n_gen=10"`` follows an offline planner's plan under the online rules
(``planners.follow.PlanTeacher``); any planner spec of an online planner works. The policy still runs, so values and states are recorded
the same way. With ``teacher_p`` < 1 (DAgger, Ross et al. 2011) each decision executes the
teacher's action only with that probability and the policy's own sampled action otherwise;
the teacher's action is recorded as the label either way, so the policy learns what the
teacher would do in the states the policy itself reaches.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..core.config import SimConfig
from ..core.generator import generate_scenario
from ..core.testsets import TRAINING_SEED_LIMIT
from ..policy.features import Frame, collate
from ..policy.numpy_policy import NumpyPolicy
from ..policy.spec import ModelConfig
from .env import HetuavEnv
from .improve import planner_teacher, rollout_teacher


@dataclass
class Decision:
    frame: Frame
    h: np.ndarray
    """(d,) LSTM h before the decision."""
    c: np.ndarray
    action: int
    logp: float
    value: float
    reward: float = 0.0
    weight: float = 1.0
    """Weight of this decision's label in the imitation loss (the rollout teacher's ``boost``
    where looking ahead changed the policy's choice)."""


@dataclass
class Episode:
    scenario: str
    seed: int
    sequences: list[list[Decision]]
    """One list per UAV, in decision order."""
    metrics: dict[str, Any] = field(default_factory=dict)

    @property
    def decisions(self) -> int:
        return sum(len(s) for s in self.sequences)


class _Slot:
    """One env slot of the lockstep batch: a running episode."""

    def __init__(self):
        self.env: HetuavEnv | None = None
        self.episode: Episode | None = None
        self.h = self.c = None
        self.teacher = None


class RolloutWorker:
    def __init__(self, model: ModelConfig, scenarios: list[str], weights: list[float], seed: int,
                 envs: int = 8, cct: bool = True, teacher: str | None = None, fleet: str | None = None,
                 eta: float = 10.0):
        self.model = model
        self.scenarios = list(scenarios)
        self.fleet = fleet
        """Fleet family of every instance (``generator.FLEETS``); None: each scenario's own."""
        w = np.asarray(weights, dtype=np.float64)
        self.weights = w / w.sum()
        self.rng = np.random.default_rng(seed)
        self.n_envs = int(envs)
        self.sim_config = SimConfig(cct=bool(cct), eta=float(eta))
        """Rules of every episode: CCT on or off, and eta, the wastage of a task not done (reward W)."""
        self._envs: dict[str, HetuavEnv] = {}
        self.policy: NumpyPolicy | None = None
        self._fixed: list[tuple[str, int]] | None = None
        self.teacher = teacher
        """Teacher spec (a planner spec: ``improve.planner_teacher``, or the rollout teacher
        ``rollout:...``, ``improve.rollout_teacher``); each slot has its own planner teacher (a plan teacher holds the plan
        of its slot's episode)."""
        self.improver = rollout_teacher(teacher) if teacher is not None else None
        """The rollout teacher (the current policy improved by look-ahead), if that is the spec."""

    def set_weights(self, weights: dict[str, np.ndarray]) -> None:
        self.policy = NumpyPolicy(self.model, weights)

    def _env(self, slot: int, scenario: str) -> HetuavEnv:
        """The env of (slot, scenario), made once: an env has fixed sizes, slots run at once."""
        key = (slot, scenario)
        if key not in self._envs:
            family = {} if self.fleet is None else {"fleet": self.fleet}
            self._envs[key] = HetuavEnv(lambda s, sc=scenario: generate_scenario(sc, s, **family),
                                        sim_config=self.sim_config, window=self.model.window,
                                        time_scale=self.model.time_scale)
        return self._envs[key]

    def _start(self, i: int, penalty: float) -> None:
        slot = self._slots[i]
        if self._fixed is not None:
            sc, seed = self._fixed.pop(0)
        else:
            sc = self.scenarios[int(self.rng.choice(len(self.scenarios), p=self.weights))]
            seed = int(self.rng.integers(0, TRAINING_SEED_LIMIT))
        if not 0 <= seed < TRAINING_SEED_LIMIT:
            raise ValueError(f"training seed {seed} outside [0, {TRAINING_SEED_LIMIT}): test-set seeds are never used")
        env = self._env(i, sc)
        env.rollback_penalty = penalty
        env.reset(seed=seed)
        n = env.sizes[0]
        slot.env = env
        slot.episode = Episode(sc, seed, [[] for _ in range(n)])
        slot.h, slot.c = self.policy.initial_state(n)
        if self.teacher is not None and self.improver is None:
            if slot.teacher is None:
                slot.teacher = planner_teacher(self.teacher)
            slot.teacher.reset(env.instance, seed)

    def collect(self, min_decisions: int, penalty: float, greedy: bool = False,
                episodes: list[tuple[str, int]] | None = None, teacher_p: float = 1.0) -> list[Episode]:
        """Run episodes until at least ``min_decisions`` decisions are recorded; whole episodes only.

        ``greedy``: take the most probable action (evaluation) instead of sampling.
        ``episodes``: run exactly these (scenario, seed) episodes instead (evaluation).
        ``teacher_p``: with a teacher, the probability that a decision executes the teacher's
        action (the recorded action is the teacher's in any case); 1 = behaviour cloning.
        """
        assert self.policy is not None, "set_weights first"
        pol, cfg = self.policy, self.model
        self._fixed = list(episodes) if episodes is not None else None
        if self._fixed is not None:
            min_decisions = 1 << 62
        n_slots = self.n_envs if self._fixed is None else min(self.n_envs, len(self._fixed))
        self._slots = [_Slot() for _ in range(n_slots)]
        for i in range(len(self._slots)):
            self._start(i, penalty)
        done: list[Episode] = []
        recorded = 0
        running = set(range(len(self._slots)))
        while running:
            pending: list[tuple[int, int]] = []     # (slot, uav) needing an action
            frames: list[Frame] = []
            for i in list(running):
                slot = self._slots[i]
                while True:  # advance dead steps until a live decision or the episode's end
                    env = slot.env
                    agent = env.agent_selection
                    _, rew, term, trunc, info = env.last()
                    u = env.agent_name_mapping[agent]
                    seq = slot.episode.sequences[u]
                    if seq:
                        seq[-1].reward += float(rew)
                    if term or trunc:
                        env.step(None)
                        if not env.agents:
                            slot.episode.metrics = dict(env.schedule().metrics)
                            done.append(slot.episode)
                            recorded += slot.episode.decisions
                            more = self._fixed is None or bool(self._fixed)
                            if more and recorded + self._in_flight(i) < min_decisions:
                                self._start(i, penalty)
                                continue
                            running.discard(i)
                            break
                        continue
                    frames.append(cfg.frame(env.builders[u].last, u, env.instance))
                    pending.append((i, u))
                    break
            if not pending:
                continue
            batch = collate(frames)
            h0 = np.stack([self._slots[i].h[u] for i, u in pending])
            c0 = np.stack([self._slots[i].c[u] for i, u in pending])
            logits, values, (h1, c1) = pol.forward(batch, (h0, c0))
            if greedy:
                actions = np.argmax(logits, axis=-1)
            else:
                g = self.rng.gumbel(size=logits.shape).astype(np.float32)
                actions = np.argmax(logits + g, axis=-1)                               # sample ~ softmax(logits)
            lse = _logsumexp(logits)
            for k, (i, u) in enumerate(pending):
                slot = self._slots[i]
                a = executed = int(actions[k])
                weight = 1.0
                if self.improver is not None:
                    h, c = slot.h.copy(), slot.c.copy()
                    h[u], c[u] = h1[k], c1[k]
                    a, info = self.improver.choose(slot.env.unwrapped.sim, slot.env.builders, h, c, pol, logits[k])
                    weight = self.improver.boost if info["changed"] else 1.0
                elif self.teacher is not None:
                    a = int(slot.teacher.decide(slot.env.unwrapped.sim.view(u)))
                if self.teacher is not None and (teacher_p >= 1.0 or self.rng.random() < teacher_p):
                    executed = a
                slot.episode.sequences[u].append(Decision(frames[k], h0[k], c0[k], a,
                                                          float(logits[k, a] - lse[k]), float(values[k]),
                                                          weight=weight))
                slot.h[u], slot.c[u] = h1[k], c1[k]
                slot.env.step(executed)
        return done

    def _in_flight(self, skip: int) -> int:
        """Decisions already recorded in the other slots' running episodes."""
        return sum(s.episode.decisions for j, s in enumerate(self._slots) if j != skip and s.env.agents)


def _logsumexp(x: np.ndarray) -> np.ndarray:
    m = x.max(-1, keepdims=True)
    return (m + np.log(np.exp(x - m).sum(-1, keepdims=True)))[:, 0]


# ---------------------------------------------------------------------- worker processes
def worker_main(conn, model: dict, scenarios, weights, seed: int, envs: int, cct: bool,
                fleet: str | None = None, eta: float = 10.0) -> None:
    """Body of a rollout worker process: receive (command, payload), answer over ``conn``.

    Commands: ("collect", (weights, min_decisions, penalty, teacher, teacher_p)) -> list[Episode];
    ("close", None) -> exit.
    """
    try:
        from threadpoolctl import threadpool_limits
        threadpool_limits(1, user_api="blas")
    except ImportError:
        pass
    cfg = ModelConfig.from_dict(model)
    workers: dict[Any, RolloutWorker] = {}
    while True:
        cmd, payload = conn.recv()
        if cmd == "close":
            conn.close()
            return
        w, min_decisions, penalty, teacher, teacher_p = payload
        if teacher not in workers:
            workers[teacher] = RolloutWorker(cfg, scenarios, weights, seed + 7 * len(workers), envs, cct, teacher,
                                             fleet, eta)
        wk = workers[teacher]
        wk.set_weights(w)
        try:
            conn.send(wk.collect(min_decisions, penalty, teacher_p=teacher_p))
        except Exception as e:  # report, don't hang the learner
            conn.send(RuntimeError(f"rollout worker failed: {e.__class__.__name__}: {e}"))
