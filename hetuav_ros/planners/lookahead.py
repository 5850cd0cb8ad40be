"""``lookahead``: decision-time search in every UAV (rollout on the UAV's own model of the world).

Each UAV, at each of its decisions, does what Bertsekas' rollout does, decentralised in the
style of Dec-MCTS (each robot searches over its own actions with a model of the others'
intentions built from what they broadcast):

1. **Model.** ``Simulator.from_view(view)``: the world as the deciding UAV knows it (its
   ``UavView``: positions, states, targets and pre-locks, remaining flights and executions,
   countdown deadlines, task states and remaining requirements, the gathering history). No
   simulator handle is ever given to the planner; the view is all it reads, so a UAV node
   (``Belief.view()``) and the simulator (``Simulator.view()``) get the same decision from
   the same view. Speeds and durations are nominal; hidden tasks are not in the model.
2. **Candidates.** The legal actions, the base policy's own choice first, then in the
   prior's order: ``policy`` (the learned policy's probabilities for this UAV, from its own
   LSTM state and window), ``base`` (by flight time) or ``uniform`` (a seeded shuffle). The
   first ``budget`` are searched.
3. **Play-outs.** Each candidate is applied in a fork of the model and the mission is played
   to its end with the base policy deciding for every UAV, the deciding one included:
   ``earliest`` (``planners.simple.EarliestStartPlanner``: the task whose coalition it
   expects to start first), ``greedy`` (``GreedyPlanner``: join-first nearest task) or ``policy`` (the
   learned policy; the deciding UAV continues from its own LSTM state and window, the
   others, whose states it cannot know, from fresh ones) or ``plan`` (``PlanTeacher``: a GA
   plan of the whole mission followed under the online rules, the earliest-start rule where
   the plan has nothing legal; every UAV computes the same plan at the mission's start from
   the instance and the episode seed, so the UAVs predict one another consistently without
   a word exchanged). The others' future choices are thus predicted by the base policy.

   The common plan is the one of the GA's ``plan_top`` best plans that ends first when the
   UAVs follow it under the online rules: plans of the same plan-mode makespan differ there,
   by CCT countdowns that expire while a partner is still on its way. After an event its
   view shows (a UAV failed, a task appeared or was requested at run time), a UAV re-plans
   the residual mission (``UavView.replan_start``: the UAVs where they were and the open
   tasks at the first decision after the world's latest re-plan point) at its first
   decision after it, with a small GA and the episode seed, and follows that plan until the
   next event. With ``replan=events`` the planner asks for re-plan points (``replan_points``,
   ``base.rules_for``): at the event every UAV that is not executing drops its pre-lock and
   decides at once, from the same residual mission. With ``rules=plan`` a UAV that was
   executing then and decides later plans from that same mission too (so every UAV holds
   the same plan); under the online rules it plans from its own later view. A task hidden
   at the start is in no plan until a view shows it.
4. **Choice.** The lowest play-out cost: the model's makespan plus ``t_limit`` per task left
   undone; ties go to the lower sum of task completion times (a schedule that finishes its
   other tasks earlier), then to the earlier candidate (the prior's order, so the base's own
   choice wins a tie). With the base's action among the candidates and an exact model this
   is never worse than the base policy (the rollout's cost improvement property).

Options (planner spec ``lookahead:budget=8,base=plan,prior=policy,...``; the defaults are
the measured best at the decision cost the project targets, docs/BENCHMARKS.md "Look-ahead"):

- ``budget``: play-outs per decision (int >= 0; default 8). 0 or 1: the base policy's
  action, no search. A decision with one legal action costs nothing.
- ``base``: ``plan`` (default), ``earliest``, ``greedy`` or ``policy``.
- ``plan_gens``: ``base=plan``: the GA's generations (int >= 1, default 50; population 100),
  the plan's one-time cost in every UAV at the mission's start.
- ``plan_top``: ``base=plan``: how many of the GA's best plans the common plan is picked
  from by their online end time (int >= 0, default 100; 0: the GA's best as it is).
- ``replan``: ``base=plan``: ``events`` (default: re-plan after a failure or a new task, as
  above) or ``never`` (the plan of the first decision to the end: the common plan, or the
  plan of the visible tasks when some are hidden at the start; the earliest-start rule
  takes what it does not cover).
- ``replan_gens``: ``replan=events``: the re-planning GA's generations (int >= 1, default
  10; population 50, the budget of GA with re-planning in the robustness benchmark).
- ``replan_top``: ``replan=events``: how many of the re-planning GA's best plans the
  residual plan is picked from by their online end time from the residual state, as
  ``plan_top`` does for the common plan (int >= 0, default 0: the GA's best as it is; 50
  measured no better under failures and appearing tasks, docs/LOOKAHEAD.md).
- ``rules``: ``online`` (default: the online rules) or ``plan`` (``base=plan``,
  ``replan=events``: the mission runs in plan mode, every UAV follows its plan and goes home
  when it is over, and every UAV re-plans from the re-plan point's residual mission)
- ``plan_cache``: ``base=plan``: a directory where plans are kept by (instance, GA
  settings, seed, residual state); the UAV processes of one host then make each once (the
  first plans, the others wait and read it) and get the plan each would have made. The
  launcher sets it.
- ``prior``: ``policy`` (default), ``base`` or ``uniform``.
- ``path``: the policy file for ``base=policy`` or ``prior=policy`` (default the shipped one).
- ``seed``: extra seed of the ``uniform`` prior (mixed with the episode seed and the UAV id).
- ``time_limit``: opt-in wall-clock cap per decision in seconds (default None: off). Once
  it is passed no further candidate is played out; results then depend on the machine, and
  a lockstep swarm no longer reproduces ``run_episode`` exactly.

State: every UAV's state (its policy LSTM state and window, its decision count) is kept per
UAV id and read only at that UAV's decisions, so one planner object deciding for a whole
fleet in-process decides exactly as one object per UAV node.

Labelling hook (expert iteration, ``training/expert_label.py``): ``observer``, when set, is
called once per decision with a ``SearchRecord`` (the candidates searched, their play-out
costs, the choice); ``exact_costs = True`` switches the pruning of play-outs off so that
every searched candidate's cost is its exact play-out cost, not infinity. Neither changes
a decision (the pruning only cuts play-outs that cannot win; tested).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from typing import Any, Callable

import numpy as np

from ..core.config import SimConfig
from ..core.errors import InputError
from ..core.model import Instance
from ..core.simulator import Simulator
from ..core.view import CANCELLED, DONE, FAILED, HIDDEN, TASK_FAILED, UavView, residual_start
from .base import OnlinePlanner, Plan, register
from .follow import PlanTeacher, cached_plan
from .ga import GaPlanner
from .policy import PolicyPlanner
from .simple import EarliestStartPlanner, GreedyPlanner

DEFAULT_BUDGET = 8
"""Play-outs per decision unless ``budget`` says otherwise."""
BASES = ("greedy", "earliest", "policy", "plan")
DEFAULT_BASE = "plan"
PRIORS = ("base", "policy", "uniform")
REPLANS = ("events", "never")
RULES = ("online", "plan")
"""``rules``: the rules of the world the look-ahead asks for (``base.rules_for``)."""


def makes_a_plan(spec) -> bool:
    """Whether planner spec ``spec`` (a ``spec.PlannerSpec``) is a look-ahead that makes the
    common plan at ``reset`` (``base=plan``, the default)."""
    return spec.inner is None and spec.name == "lookahead" and spec.options.get("base", DEFAULT_BASE) == "plan"


REPLAN_POP = 50
"""Population of the re-planning GA (``replan_gens`` generations; GA-with-re-planning's budget)."""


def _events(view: UavView) -> tuple:
    """What of the mission's events ``view`` shows: the failed UAVs, the hidden tasks, the
    number of tasks (tasks requested at run time add to it)."""
    return (tuple(np.flatnonzero(view.uav_state == FAILED).tolist()),
            tuple(np.flatnonzero(view.task_status == HIDDEN).tolist()), int(view.instance.p))


@dataclass(frozen=True)
class SearchRecord:
    """What one decision's search saw and did (for the ``observer`` hook)."""

    uav: int
    decision: int
    """This UAV's decision index in the episode (0 = its first)."""
    legal: np.ndarray
    """(p+1,) bool: the view's decision mask."""
    probs: np.ndarray | None
    """(p+1,) the policy prior's probabilities (None without a policy)."""
    base_action: int
    candidates: tuple[int, ...]
    """The actions played out, in search order (empty: one legal action, budget <= 1, or none
    allowed by the model)."""
    costs: tuple[float, ...]
    """Play-out cost of each candidate (makespan + t_limit per undone task); inf where a
    play-out was pruned (only with ``exact_costs`` False) or cut by ``time_limit``."""
    finishes: tuple[float, ...]
    """Sum of task completion times of each candidate's play-out (the first tie-break)."""
    action: int
    """The decision."""


@register("lookahead")
class LookaheadPlanner(OnlinePlanner):
    name = "lookahead"

    def __init__(self, budget: int = DEFAULT_BUDGET, base: str = DEFAULT_BASE, prior: str = "policy",
                 path: str | None = None, seed: int = 0, time_limit: float | None = None, plan_gens: int = 50,
                 plan_cache: str | None = None, replan: str = "events", replan_gens: int = 10,
                 plan_top: int = 100, replan_top: int = 0, rules: str = "online"):
        if isinstance(budget, bool) or not isinstance(budget, (int, np.integer)) or budget < 0:
            raise InputError("budget", budget, "must be an integer >= 0 (play-outs per decision)")
        if base not in BASES:
            raise InputError("base", base, f"must be one of {', '.join(BASES)}")
        if prior not in PRIORS:
            raise InputError("prior", prior, f"must be one of {', '.join(PRIORS)}")
        if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)):
            raise InputError("seed", seed, "must be an integer")
        if isinstance(plan_gens, bool) or not isinstance(plan_gens, (int, np.integer)) or plan_gens < 1:
            raise InputError("plan_gens", plan_gens, "must be an integer >= 1 (GA generations of base=plan)")
        if isinstance(plan_top, bool) or not isinstance(plan_top, (int, np.integer)) or plan_top < 0:
            raise InputError("plan_top", plan_top, "must be an integer >= 0 (plans the common plan is picked from)")
        if isinstance(replan_top, bool) or not isinstance(replan_top, (int, np.integer)) or replan_top < 0:
            raise InputError("replan_top", replan_top, "must be an integer >= 0 (plans a re-plan is picked from)")
        if replan not in REPLANS:
            raise InputError("replan", replan, f"must be one of {', '.join(REPLANS)}")
        if rules not in RULES:
            raise InputError("rules", rules, f"must be one of {', '.join(RULES)}")
        if rules == "plan" and (base != "plan" or replan != "events"):
            raise InputError("rules", rules, "needs base=plan and replan=events (in plan mode a UAV goes home when "
                                             "its plan says so, and only re-plan points wake idle UAVs)")
        if isinstance(replan_gens, bool) or not isinstance(replan_gens, (int, np.integer)) or replan_gens < 1:
            raise InputError("replan_gens", replan_gens, "must be an integer >= 1 (GA generations of a re-plan)")
        if time_limit is not None and (isinstance(time_limit, bool) or not isinstance(time_limit, (int, float))
                                       or not math.isfinite(time_limit) or time_limit <= 0):
            raise InputError("time_limit", time_limit, "must be a finite number of seconds > 0, or omitted")
        self.budget, self.base, self.prior = int(budget), base, prior
        self.seed, self.time_limit = int(seed), time_limit
        self.rules = rules
        self.plan_rules = rules == "plan"
        """``rules=plan``: the world runs in plan mode (``base.rules_for``): any open task and the
        base are legal and idle UAVs are woken only at re-plan points, so a UAV the plan leaves
        idle goes home instead of taking a task planned for another."""
        self.config = SimConfig(plan_mode=self.plan_rules)
        """The rules the model plays by: the paper's (CCT on, its parameters), in plan mode with
        ``rules=plan``."""
        self.rule = GreedyPlanner() if base == "greedy" else EarliestStartPlanner()
        """The rule-based base policy (stateless; unused with ``base=policy``; ``plan``'s fallback)."""
        if plan_cache is not None and (not isinstance(plan_cache, str) or not plan_cache):
            raise InputError("plan_cache", plan_cache, "must be a directory name")
        self.plan_gens, self.plan_cache = int(plan_gens), plan_cache
        self.replan, self.replan_gens, self.plan_top = replan, int(replan_gens), int(plan_top)
        self.replan_top = int(replan_top)
        self.replan_points = base == "plan" and replan == "events"
        """Re-plan points (``base.rules_for``): at an event the UAVs that are not executing decide
        again at once, from the same view, so they make the same residual plan."""
        self.follower = (PlanTeacher(GaPlanner(n_gen=self.plan_gens, online_top=self.plan_top), fallback=self.rule,
                                     cache_dir=plan_cache)
                         if base == "plan" else None)
        """``base=plan``: the mission's common plan (made at the first decision that needs it, or by
        ``common_plan``) followed under the online rules."""
        self.replanner = GaPlanner(n_gen=self.replan_gens, pop_size=REPLAN_POP, online_top=self.replan_top)
        """``base=plan, replan=events``: the GA that re-plans the residual mission after an event."""
        self.own: dict[int, tuple[tuple, PlanTeacher]] = {}
        """``base=plan``: per UAV id, the events its plan accounts for and the plan it follows."""
        self.plans: dict[str, Plan] = {}
        """Plans made in this process, by (instance, GA, seed, residual state): a UAV that asks
        for the plan of the state another already planned gets that plan, the one it would make."""
        self.policy = PolicyPlanner(path=path) if "policy" in (base, prior) else None
        """The learned policy: its per-UAV rows hold each UAV's OWN LSTM state and window."""
        self.instance: Instance | None = None
        self.nominal: Instance | None = None
        """The instance of ``reset`` (``instance`` grows with tasks requested at run time)."""
        self.episode_seed = 0
        self.decisions: dict[int, int] = {}
        """Decisions taken so far, per UAV id."""
        self.playouts = 0
        """Play-outs run in this episode (all UAVs)."""
        self.observer: Callable[[SearchRecord], None] | None = None
        """Called with each decision's ``SearchRecord`` (the labelling hook); None: nothing."""
        self.exact_costs = False
        """True: no pruning, every searched candidate's play-out runs to its end (same decisions)."""

    def settings(self) -> dict[str, Any]:
        s: dict[str, Any] = {"budget": self.budget, "base": self.base, "prior": self.prior}
        if self.policy is not None:
            s["path"] = str(self.policy.path)
        if self.prior == "uniform":
            s["seed"] = self.seed
        if self.time_limit is not None:
            s["time_limit"] = self.time_limit
        if self.plan_rules:
            s["rules"] = self.rules
        if self.base == "plan":
            s["plan_gens"] = self.plan_gens
            s["plan_top"] = self.plan_top
            s["replan"] = self.replan
            if self.replan == "events":
                s["replan_gens"] = self.replan_gens
                s["replan_top"] = self.replan_top
        return s

    def reset(self, instance: Instance, seed: int) -> None:
        self.instance, self.episode_seed = instance, int(seed)
        self.decisions = {}
        self.playouts = 0
        self.rule.reset(instance, seed)
        if self.policy is not None:
            self.policy.reset(instance, seed)
        self.nominal = instance
        self.own, self.plans = {}, {}
        if self.follower is not None:
            self.follower.plan = None  # made at the first decision that follows it (common_plan)

    def prepare(self) -> None:
        """The one-time work at the mission's start that needs no view, after ``reset``: with
        ``base=plan`` the common plan (the launcher does it before the nodes start; a UAV that
        is not prepared makes it at its first decision that follows it)."""
        if self.follower is not None:
            self.common_plan()

    def common_plan(self) -> Plan:
        """``base=plan``: the mission's plan, the same in every UAV (GA on the instance and the
        episode seed), made once (kept in ``plan_cache`` when set: the launcher makes it there
        before it starts the nodes)."""
        assert self.follower is not None and self.nominal is not None, "base=plan, after reset"
        if self.follower.plan is None:
            plan = cached_plan(self.follower.planner, self.nominal, self.episode_seed, cache_dir=self.plan_cache,
                               memo=self.plans)
            plan.check(self.nominal)
            self.follower.plan = plan
        return self.follower.plan

    def _own_follower(self, view: UavView) -> PlanTeacher:
        """``base=plan``: the plan UAV ``view.uav`` follows now. The common plan while its views
        have shown nothing but the nominal mission (no UAV failed, no task hidden or added);
        otherwise a plan of the residual mission as its view shows it (GA, the episode seed),
        made by the UAV itself at its first decision after the event (``replan=events``, kept
        until the next event) or at its first decision only (``replan=never``). A hidden task
        is in no plan. Once the last hidden task has appeared a view looks nominal again, but
        the common plan (the whole mission from t = 0) is not the residual mission's: a UAV
        that has left the common plan never returns to it."""
        u = int(view.uav)
        events = _events(view)
        own = self.own.get(u)
        if own is not None and (own[0] == events or self.replan == "never"):
            return own[1]
        if events == ((), (), self.nominal.p) and (own is None or own[1] is self.follower):
            self.common_plan()
            follower = self.follower
        else:
            # rules=plan: the residual mission at the world's latest re-plan point, the same for
            # every UAV (one that was executing then plans what the others planned); online:
            # its own view's (measured better there: docs/LOOKAHEAD.md, "Re-planning")
            start = view.replan_start if self.plan_rules else None
            if start is None or start.task_open.shape[0] != view.instance.p:  # (a task requested since)
                start = residual_start(view)
            plan = cached_plan(self.replanner, view.instance, self.episode_seed, start=start,
                               cache_dir=self.plan_cache, memo=self.plans)
            plan.check(view.instance)
            follower = self.follower.following(plan)
        self.own[u] = (events, follower)
        return follower

    # ------------------------------------------------------------------ one decision
    def decide(self, view: UavView) -> int:
        if view.instance is not self.instance:
            if self.instance is not None and view.instance.p > self.instance.p and view.instance.extends(self.instance):
                self.instance = view.instance  # tasks requested at run time: the plan has none of them
            else:  # decide() without reset(): a new episode
                self.reset(view.instance, 0)
        u = int(view.uav)
        k = self.decisions.get(u, 0)
        self.decisions[u] = k + 1
        probs = self._own_policy_step(view)
        if self.follower is not None:
            self._own_follower(view)  # re-planned at the first decision after an event, whatever it offers
        legal = np.flatnonzero(view.mask)
        if legal.size == 1:
            return self._report(view, k, probs, int(legal[0]), [], [], int(legal[0]))
        base_action = self._base_action(view, probs)
        if self.budget <= 1:
            return self._report(view, k, probs, base_action, [], [], base_action)
        cands = self._candidates(view, legal, base_action, probs, k)[:self.budget]
        t_stop = None if self.time_limit is None else time.monotonic() + self.time_limit
        model = Simulator.from_view(view, self.config)
        # a stale view can disagree with the model it implies (a peer's target that its
        # remaining requirements do not show): search only what both allow; the base's
        # action, legal in the view, stands when the model allows none of them
        in_model = model.mask(u)
        cands = [a for a in cands if in_model[a]]
        best, best_key = base_action, None
        keys: list[tuple[float, float]] = []
        for i, a in enumerate(cands):
            if i and t_stop is not None and time.monotonic() > t_stop:
                break
            bound = math.inf if best_key is None or self.exact_costs else best_key[0]
            keys.append(self._playout(model, u, int(a), bound))
            key = (*keys[-1], i)
            if best_key is None or key < best_key:
                best, best_key = int(a), key
        return self._report(view, k, probs, base_action, cands[:len(keys)], keys, best)

    def _report(self, view: UavView, k: int, probs: np.ndarray | None, base_action: int, cands: list[int],
                keys: list[tuple[float, float]], action: int) -> int:
        """Hand the decision to the ``observer`` (if any); return ``action``."""
        if self.observer is not None:
            self.observer(SearchRecord(int(view.uav), k, np.asarray(view.mask, dtype=bool).copy(),
                                       None if probs is None else probs.copy(), int(base_action),
                                       tuple(int(a) for a in cands), tuple(c for c, _ in keys),
                                       tuple(f for _, f in keys), int(action)))
        return action

    def _own_policy_step(self, view: UavView) -> np.ndarray | None:
        """Advance this UAV's own LSTM state and window (as the policy planner does at each of
        its decisions) and return its action probabilities, or None without a policy."""
        if self.policy is None:
            return None
        return self.policy.step(view)

    def _base_action(self, view: UavView, probs: np.ndarray | None) -> int:
        if self.base == "policy":
            return int(np.argmax(probs))
        if self.follower is not None:
            return self.own[int(view.uav)][1].decide(view)
        return self.rule.decide(view)

    def _candidates(self, view: UavView, legal: np.ndarray, base_action: int, probs: np.ndarray | None,
                    k: int) -> list[int]:
        """Legal actions in the prior's order, the base's action first."""
        if self.prior == "policy":
            order = sorted(legal.tolist(), key=lambda a: (-float(probs[a]), a))
        elif self.prior == "uniform":
            rng = np.random.default_rng(np.random.SeedSequence([self.episode_seed, self.seed, int(view.uav), k, 4099]))
            order = rng.permutation(legal).tolist()
        else:
            ft = view.flight_times()
            order = sorted(legal.tolist(), key=lambda a: (float(ft[a]), a))
        return [base_action] + [a for a in order if a != base_action]

    # ------------------------------------------------------------------ play-outs
    def _playout(self, model: Simulator, u: int, action: int, bound: float) -> tuple[float, float]:
        """(cost, sum of task completion times) of ``action`` followed by the base policy;
        (inf, inf) as soon as the play-out's clock passes ``bound``, the best cost so far: its
        makespan is at least its clock, so it cannot win (the pruning changes no decision)."""
        self.playouts += 1
        sim = model.fork()
        sim.act(action)
        actor = self._playout_actor(u)
        while not sim.done:
            if sim.t > bound + 1e-6:
                return math.inf, math.inf
            sim.act(actor.decide(sim.view()))
        st = sim.task_status
        undone = int(np.sum((st != DONE) & (st != TASK_FAILED) & (st != CANCELLED)))
        cost = float(sim.end_time) + sim.t_limit * undone
        finish = sum(r[-1].end for r in sim.runs if r)
        # rounded: float noise in the last digits must not decide between equal schedules
        return round(cost, 9), round(float(finish), 9)

    def _playout_actor(self, u: int) -> OnlinePlanner:
        if self.follower is not None:
            return self.own[u][1]  # the deciding UAV's plan, for every UAV of its model
        if self.base != "policy":
            return self.rule
        return self.policy.fork_for(u)
