"""Settings of the simulator (CCT, reward) and of the perturbations (paper sections 4.2, 5.5)."""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, fields
from typing import Any

from .errors import InputError


@dataclass(frozen=True)
class SimConfig:
    """Rules of an episode that are settings rather than instance data."""

    cct: bool = True
    """Cascaded Commitment Timeout on (paper 4.2). Off = the "w/o CCT" ablation; deadlocks are then detected."""
    alpha: float = 1.5
    """CCT: weight of the estimated flight time d in tau = alpha*d + beta*(k-1)*t_hist (Equation 5)."""
    beta: float = 1.2
    """CCT: weight of the gathering term (Equation 5)."""
    t_hist0: float = 1.0
    """CCT: t_hist before any task has started in the episode (time units)."""
    cct_min: float = 0.5
    """CCT: floor on tau, so a UAV already at a task cannot time out in zero time and loop."""
    eta: float = 10.0
    """Wastage of a task not done (Equation 4)."""
    t_limit: float | None = None
    """Episode time limit; None = the instance's t_limit (100 by default, paper 4.1.3)."""
    plan_mode: bool = False
    """Executing an offline plan: any open task is a legal target and return to base is always legal."""
    replan_on_events: bool = False
    """Re-plan points: after a UAV failure or a task appearance, every alive UAV not executing
    a task drops its pre-lock (not a rollback) and decides again from where it is, so an
    offline planner can re-plan the residual problem (see planners/replan.py)."""
    max_decisions: int = 200_000
    """Safety net: more decisions than this in one episode is a bug, reported as an error."""

    def __post_init__(self) -> None:
        for name in ("alpha", "beta", "t_hist0", "cct_min", "eta"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise InputError(f"sim.{name}", v, "must be a finite number >= 0")
        if self.cct and self.cct_min <= 0:
            raise InputError("sim.cct_min", self.cct_min, "must be > 0 when CCT is on")
        if self.t_limit is not None and (not math.isfinite(self.t_limit) or self.t_limit <= 0):
            raise InputError("sim.t_limit", self.t_limit, "must be a finite number > 0")

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Perturbation:
    """Perturbations of paper section 5.5, each a level in [0, 1], drawn from the run's seed.

    - ``failure_prob``: each UAV fails with this probability at a time uniform in
      (0, ``failure_horizon``); it stops where it is and leaves its coalition.
    - ``param_variation`` v: each UAV's speed and each task's duration are drawn from
      [1-v, 1+v] x nominal, floored at ``min_factor`` x nominal. Planners see nominal values.
    - ``dynamic_rate``: round(rate * p) tasks are hidden at t = 0 and appear at times uniform
      in (0, ``appear_horizon``).
    """

    failure_prob: float = 0.0
    param_variation: float = 0.0
    dynamic_rate: float = 0.0
    failure_horizon: float = 30.0
    """Failure times are uniform in (0, failure_horizon) (about the paper's mean makespan)."""
    appear_horizon: float = 20.0
    """Appearance times of dynamic tasks are uniform in (0, appear_horizon)."""
    min_factor: float = 0.1
    """Physical floor on a perturbed speed or duration, as a fraction of nominal."""

    def __post_init__(self) -> None:
        for name in ("failure_prob", "param_variation", "dynamic_rate"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not (0.0 <= v <= 1.0):
                raise InputError(f"perturbation.{name}", v, "must be a number in [0, 1]")
        for name in ("failure_horizon", "appear_horizon", "min_factor"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise InputError(f"perturbation.{name}", v, "must be a finite number > 0")

    @property
    def any(self) -> bool:
        return self.failure_prob > 0 or self.param_variation > 0 or self.dynamic_rate > 0

    def to_dict(self) -> dict[str, Any]:
        return {f.name: getattr(self, f.name) for f in fields(self)}
