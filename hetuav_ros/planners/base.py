"""The planner interface and the one loop that runs a planner through the simulator."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..core.config import Perturbation, SimConfig
from ..core.errors import InputError
from ..core.model import Instance
from ..core.schedule import Schedule
from ..core.simulator import Simulator, StartState
from ..core.view import DONE, OPEN, UavView


class OnlinePlanner:
    """Decides for one UAV at a time from its view. Subclasses set ``name`` and ``decide``."""

    name = "online"
    kind = "online"

    def reset(self, instance: Instance, seed: int) -> None:
        """Called once before each episode."""

    def decide(self, view: UavView) -> int:
        """Return a legal action for ``view.uav`` (``view.mask[action]`` is True)."""
        raise NotImplementedError

    def settings(self) -> dict[str, Any]:
        return {}


@dataclass
class Plan:
    """An offline plan: for each UAV, the tasks (0-based ids) it visits, in order."""

    sequences: list[list[int]]
    info: dict[str, Any] = field(default_factory=dict)

    def check(self, instance: Instance) -> None:
        if len(self.sequences) != instance.n:
            raise InputError("plan.sequences", len(self.sequences), f"expected one sequence per UAV ({instance.n})")
        for u, seq in enumerate(self.sequences):
            for j in seq:
                if not isinstance(j, (int, np.integer)) or not 0 <= j < instance.p:
                    raise InputError(f"plan.sequences[{u}]", j, f"task ids are integers in [0, {instance.p})")


class OfflinePlanner:
    """Plans the whole mission up front. Subclasses set ``name`` and ``plan``.

    ``plan(instance, seed, start=None)``: with a ``StartState`` (re-planning on the residual
    problem after a perturbation), plan only the tasks in ``start.task_open`` for the UAVs
    ``start.alive``, each starting at ``start.uav_pos[u]`` when it is free at
    ``start.uav_ready[u]``; sequences keep the original UAV and task ids (dead UAVs get []).
    ``evaluate_plan`` simulates a plan (from a start state too) with the one simulator.
    """

    name = "offline"
    kind = "offline"

    def plan(self, instance: Instance, seed: int, start: StartState | None = None) -> Plan:
        raise NotImplementedError

    def settings(self) -> dict[str, Any]:
        return {}


class PlanFollower(OnlinePlanner):
    """Executes a ``Plan`` in the simulator's plan mode: each UAV goes to the next task of its
    sequence that is still open (a task started or done without it is skipped), then home."""

    name = "plan"

    def __init__(self, plan: Plan):
        self.plan = plan
        self.next_index: list[int] = [0] * len(plan.sequences)

    def decide(self, view: UavView) -> int:
        return self.next_action(view.uav, view.task_status)

    def next_action(self, u: int, task_status: np.ndarray) -> int:
        seq = self.plan.sequences[u]
        while self.next_index[u] < len(seq):
            j = seq[self.next_index[u]]
            self.next_index[u] += 1
            if task_status[j] == OPEN:
                return j + 1
        return 0


class PlanTeacher(OnlinePlanner):
    """An offline planner's plan followed under the ONLINE rules (CCT on, online legality):
    the imitation teacher of the policy (``TrainConfig.bc_teacher``), and a way to see how
    much of a plan's quality survives decentralised execution. The planner spec
    ``online:NAME`` (``online:cache=DIR:NAME`` with a plan cache) builds one (``spec.py``).

    At each decision UAV u takes the first task of its planned sequence that is still open
    and that it still contributes to (``view.mask``); a task rolled back by CCT stays open,
    so u returns to it. When its sequence has nothing left, u goes home if it may; the online
    rule forbids going home while a legal task exists, and then ``fallback`` (greedy) decides.
    """

    kind = "online"

    def __init__(self, planner: "OfflinePlanner", fallback: OnlinePlanner | None = None,
                 cache_dir: str | None = None):
        if planner.kind != "offline":
            raise InputError("teacher", planner.name, "PlanTeacher wraps an offline planner")
        self.planner = planner
        self.cache_dir = cache_dir
        """Plans are stored here by (instance, planner settings, seed) and reused: runs that
        imitate the same teacher on the same episodes (ablations) plan each episode once."""
        self.name = f"online:{planner.name}"
        if fallback is None:
            from .simple import GreedyPlanner
            fallback = GreedyPlanner()
        self.fallback = fallback
        self.plan: Plan | None = None

    def settings(self) -> dict[str, Any]:
        return {"planner": self.planner.name, **self.planner.settings()}

    def reset(self, instance: Instance, seed: int) -> None:
        self.plan = self._cached(instance, seed)
        self.plan.check(instance)
        self.fallback.reset(instance, seed)

    def _cached(self, instance: Instance, seed: int) -> Plan:
        if not self.cache_dir:
            return self.planner.plan(instance, seed)
        import hashlib
        import json
        from pathlib import Path

        from ..core.atomic import write_text_atomic
        from ..core.instance_io import instance_digest

        key = json.dumps([instance_digest(instance), self.planner.name, self.planner.settings(), int(seed)],
                         sort_keys=True, default=str)
        path = Path(self.cache_dir) / f"{hashlib.sha256(key.encode()).hexdigest()[:32]}.json"
        try:
            stored = json.loads(path.read_text())
            if stored.get("key") == key:
                return Plan([[int(j) for j in seq] for seq in stored["sequences"]])
        except (OSError, ValueError, KeyError, TypeError):
            pass  # absent or unreadable: plan again (and overwrite it whole)
        plan = self.planner.plan(instance, seed)
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(path, json.dumps({"key": key, "sequences": plan.sequences}))
        return plan

    def decide(self, view: UavView) -> int:
        assert self.plan is not None, "reset first"
        mask = view.mask
        for j in self.plan.sequences[view.uav]:
            if mask[j + 1]:
                return j + 1
        return 0 if mask[0] else self.fallback.decide(view)


@dataclass(frozen=True)
class PlanOutcome:
    makespan: float
    """End time of the mission (t_limit on deadlock or timeout)."""
    tasks_done: int
    tasks_missing: int
    """Tasks of the (residual) mission not done."""
    deadlock: bool
    timeout: bool
    t_limit: float

    @property
    def cost(self) -> float:
        """Fitness for search: makespan, plus t_limit per task not done (lower is better)."""
        return self.makespan + self.t_limit * self.tasks_missing


def evaluate_plan(instance: Instance, plan: Plan, start: StartState | None = None,
                  seed: int = 0) -> PlanOutcome:
    """Simulate ``plan`` (plan mode, no CCT, nominal parameters) with the one simulator and
    return its outcome, without building a schedule: the fitness of GA, PSO and friends."""
    sim = Simulator(instance, SimConfig(cct=False, plan_mode=True), seed=seed, start=start)
    follower = PlanFollower(plan)
    while not sim.done:
        sim.act(follower.next_action(sim.deciding, sim.task_status))
    done = int(np.sum(sim.task_status == DONE)) - (0 if start is None else int(np.sum(~np.asarray(start.task_open))))
    failed = sim.deadlock or sim.timeout
    makespan = sim.t_limit if failed else float(sim.end_time)
    missing = int(np.sum(sim.task_status != DONE))
    return PlanOutcome(makespan, done, missing, sim.deadlock, sim.timeout, sim.t_limit)


_REGISTRY: dict[str, Callable[..., OnlinePlanner | OfflinePlanner]] = {}

_BUILTIN = {
    # planner name -> module that registers it (imported on first use, so a planner's heavy
    # dependencies (ortools, torch, ...) load only when that planner is asked for)
    "random": "simple", "greedy": "simple", "earliest": "simple",
    "dispatch": "decoding", "ga": "ga", "pso": "pso", "ha": "hungarian", "mmfa": "mmfa", "cbba": "cbba", "cpsat": "cpsat",
    "policy": "policy", "lookahead": "lookahead",
}


def register(name: str):
    """Class decorator: make a planner available to ``get_planner(name)``."""
    def deco(factory):
        _REGISTRY[name] = factory
        return factory
    return deco


def planner_names() -> list[str]:
    """Names of the planners whose module exists in this checkout."""
    import importlib.util
    return sorted(n for n, mod in _BUILTIN.items()
                  if n in _REGISTRY or importlib.util.find_spec(f"{__package__}.{mod}") is not None)


def get_planner(name: str, **options) -> OnlinePlanner | OfflinePlanner:
    """Build planner ``name`` with ``options`` (its constructor's keyword arguments); an
    option the constructor does not take is an ``InputError`` naming it. A spec with options
    and wrappers as one line of text (``online:ga:n_gen=10``): ``spec.planner_from_spec``."""
    if name not in _REGISTRY and name in _BUILTIN:
        import importlib
        try:
            importlib.import_module(f"{__package__}.{_BUILTIN[name]}")
        except ModuleNotFoundError as e:
            if e.name == f"{__package__}.{_BUILTIN[name]}":
                raise InputError("planner", name, "not available in this checkout") from None
            raise
    if name not in _REGISTRY:
        raise InputError("planner", name, f"unknown planner; known: {', '.join(planner_names())}")
    factory = _REGISTRY[name]
    _check_option_keys(name, factory, options)
    try:
        return factory(**options)
    except TypeError as e:
        raise InputError("planner", name, f"options {options}: {e}") from None


def _check_option_keys(name: str, factory: Callable, options: dict[str, Any]) -> None:
    import inspect
    try:
        params = list(inspect.signature(factory).parameters.values())
    except (TypeError, ValueError):  # no signature to read: the constructor decides
        return
    if any(p.kind is p.VAR_KEYWORD for p in params):
        return
    known = [p.name for p in params if p.kind in (p.POSITIONAL_OR_KEYWORD, p.KEYWORD_ONLY)]
    for key, value in options.items():
        if key not in known:
            raise InputError(key, value, f"unknown option of planner {name}; known: {', '.join(known) or 'none'}")


def run_episode(instance: Instance, planner: OnlinePlanner | OfflinePlanner, seed: int = 0,
                config: SimConfig | None = None, perturbation: Perturbation | None = None) -> Schedule:
    """Run one episode of ``planner`` on ``instance`` through the simulator; return the schedule.

    Offline planners are executed in plan mode without CCT (a plan does not roll back).
    Solve time (planning + decisions, seconds) is recorded in ``schedule.planner``.
    """
    config = config or SimConfig()
    if planner.kind == "offline" and perturbation is not None and perturbation.any:
        from .replan import run_episode_replanning  # re-plans the residual problem after each event
        return run_episode_replanning(instance, planner, seed, config, perturbation)
    t_start = time.perf_counter()
    info: dict[str, Any] = {}
    if planner.kind == "offline":
        plan = planner.plan(instance, seed)
        plan.check(instance)
        info = dict(plan.info)
        actor: OnlinePlanner = PlanFollower(plan)
        config = SimConfig(**{**config.to_dict(), "cct": False, "plan_mode": True})
    else:
        actor = planner
        planner.reset(instance, seed)
    sim = Simulator(instance, config, perturbation, seed=seed)
    while not sim.done:
        sim.act(actor.decide(sim.view()))
    solve_time = time.perf_counter() - t_start
    return sim.schedule(planner={"name": planner.name, "kind": planner.kind, "settings": planner.settings(),
                                 "seed": seed, "solve_time": solve_time, **({"info": info} if info else {})})
