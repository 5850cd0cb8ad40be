"""The planner interface (``OnlinePlanner``, ``OfflinePlanner``, ``Plan``) and the registry of
planners by name (``register``, ``get_planner``, ``planner_names``). Following a plan:
``follow.py``; running an episode: ``episode.py``."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np

from ..core.config import SimConfig
from ..core.errors import InputError
from ..core.model import Instance
from ..core.simulator import StartState
from ..core.view import UavView


class OnlinePlanner:
    """Decides for one UAV at a time from its view. Subclasses set ``name`` and ``decide``."""

    name = "online"
    kind = "online"
    replan_points = False
    """True: the planner is built for re-plan points (``SimConfig.replan_on_events``: after a
    UAV failure or a task appearance every UAV not executing decides again); ``rules_for``."""
    plan_rules = False
    """True: the planner is built for plan mode (``SimConfig.plan_mode``); ``rules_for``."""

    def reset(self, instance: Instance, seed: int) -> None:
        """Called once before each episode."""

    def decide(self, view: UavView) -> int:
        """Return a legal action for ``view.uav`` (``view.mask[action]`` is True)."""
        raise NotImplementedError

    def settings(self) -> dict[str, Any]:
        return {}


def rules_for(planner: Any, config: SimConfig) -> SimConfig:
    """The rules of the world ``planner`` decides in: ``config``, with re-plan points when the
    planner asks for them (``OnlinePlanner.replan_points``) and in plan mode when it asks for
    that (``plan_rules``: the look-ahead's ``rules=plan``). Every place that runs an online
    planner applies it (``run_episode``, the in-process swarm, the launcher's world and UAV
    nodes), so they all play by the same rules."""
    changes = {}
    if getattr(planner, "replan_points", False) and not config.replan_on_events:
        changes["replan_on_events"] = True
    if getattr(planner, "plan_rules", False) and not config.plan_mode:
        changes["plan_mode"] = True
    return SimConfig(**{**config.to_dict(), **changes}) if changes else config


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
    ``follow.evaluate_plan`` simulates a plan (from a start state too) with the one simulator.
    """

    name = "offline"
    kind = "offline"

    def plan(self, instance: Instance, seed: int, start: StartState | None = None) -> Plan:
        raise NotImplementedError

    def settings(self) -> dict[str, Any]:
        return {}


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
