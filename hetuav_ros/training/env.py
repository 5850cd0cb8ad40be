"""PettingZoo AEC environment over the one simulator: ``hetuav_v0``.

Environment card
================

==================  =====================================================================
Import              ``from hetuav_ros.training.env import HetuavEnv``
Id                  ``hetuav_v0``
API                 PettingZoo AEC (agents act one at a time, when the simulator says)
Agents              ``uav_0`` .. ``uav_{n-1}`` (n of the instance), all of them for the
                    whole episode (a failed UAV simply never decides again)
Action space        ``Discrete(p + 1)``: 0 = return to base, k = go to task k-1
Observation space   ``Dict`` of ``Box``es (below), the same for every agent
Action masking      ``observation["action_mask"]`` (p+1,) int8 = the decision mask
Reward              sparse, -T - W at the end (Equation 2), plus CCT rollback penalties
Parallel API        no (decisions are asynchronous events, not synchronous turns)
==================  =====================================================================

Decision order. ``agent_selection`` is the simulator's deciding UAV (``sim.deciding``).
The simulator advances event time until some UAV must decide (at t = 0 every UAV, then
whenever a UAV finishes a task, rolls back on a CCT timeout, is freed, or is woken up);
UAVs free at the same instant decide one after another in a seeded random order, each
seeing the choices made before it. So an agent may act several times in a row, and some
agents may not act for a long while.

Observations (``hetuav_ros.core.observation``, section 4.1.1; L = ``window``)::

    tasks         Box(L, p+1, 2d+dim+4) float32   task rows (row 0 = own base)
    uavs          Box(L, n, d+4+2dim)   float32   UAV rows
    mask          Box(L, p+1)           bool      decision mask of each stacked frame
    task_visible  Box(L, p+1)           bool
    uav_visible   Box(L, n)             bool
    frame_valid   Box(L,)               bool
    action_mask   Box(p+1,)             int8      the current decision's mask (= mask[-1])

An agent's observation is built once per decision of that agent (one frame pushed into
its own ``ObservationBuilder``), when it becomes ``agent_selection``; ``observe(agent)``
returns that agent's latest observation (an all-zero one, no valid frame, before its
first decision). Column tables: ``observation.feature_spec`` and the module docstring of
``observation.py``. Raw units (time units, area units) unless ``time_scale`` is given.

Actions. Illegal actions (mask 0) are refused by the simulator with
``hetuav_ros.core.errors.InputError`` (a ``ValueError``); the state is then unchanged and
the same agent still has to act. Sample with the mask
(``env.action_space(agent).sample(obs["action_mask"])``) or use the mask in the policy.

Rewards. Sparse (paper 4.1.3): when the episode ends every agent receives
R = -T - W (Equation 2), T = makespan and W = average ability wastage, exactly
``schedule.metrics["makespan"]`` and ``["ability_wastage"]`` (on timeout or deadlock T is
``t_limit`` and undone tasks count eta in W). CCT (paper 4.2): each rollback of a UAV
gives that UAV ``rollback_penalty`` (default -0.5) in the step where the rollback happens.
``rollback_penalty`` is a plain attribute, so a trainer can decay it (paper: -0.5 to -0.1)
between or during episodes. An agent's return = R + rollback_penalty x its rollbacks
(with a constant penalty). ``last()`` gives the usual cumulative reward since the agent's
previous action.

Termination and truncation. The episode ends when the simulator is done: success (every
task done or failed as uncoverable, every surviving UAV back at base) or deadlock (only
possible with CCT off) set ``terminations`` of all agents; a timeout at ``t_limit`` sets
``truncations`` of all agents. Then every agent is stepped with ``None`` once (the usual
dead-step protocol: ``agent_iter`` visits each in turn and removes it), after which
``agents`` is empty. ``infos[agent]`` holds ``{"t": sim time}`` during the episode and, at
the end, also ``makespan``, ``ability_wastage``, ``timeout``, ``deadlock``, ``rollbacks``.

Arguments. ``HetuavEnv(instance_fn, sim_config=None, perturbation=None, window=6,
rollback_penalty=-0.5, render_mode=None, time_scale=1.0)``:

- ``instance_fn``: ``seed -> Instance``, called at each reset with the episode seed, or a
  single ``Instance`` (used for every episode). The spaces are fixed: every instance must
  have the same (n, p, d, dim) as the first one (``instance_fn(0)``, called once by the
  constructor), else reset raises ``InputError``.
- ``sim_config`` (``SimConfig``), ``perturbation`` (``Perturbation``): passed to the simulator.
- ``window``: L, the number of stacked decision frames (6 in the paper).
- ``rollback_penalty``: CCT penalty per rollback (<= 0 usually).
- ``render_mode``: None, ``"ansi"`` (``render()`` returns a one-line status string) or
  ``"human"`` (prints it).

Seeding. ``reset(seed=s)`` re-seeds the environment's own generator with ``s`` and runs
the episode with seed ``s``: ``instance_fn(s)`` and ``Simulator(..., seed=s)``.
``reset()`` without a seed draws the next episode seed from the environment's own
generator (seeded from OS entropy until a seed is given). No global generator is used.
``env.episode_seed`` is the seed of the current episode.

Extras. ``env.unwrapped.sim`` is the simulator, ``env.schedule()`` the finished episode's
schedule (with ``metrics``), ``env.builders[u]`` UAV u's observation builder.

Version history:

- v0: initial version.
"""

from __future__ import annotations

from typing import Any, Callable

import gymnasium
import numpy as np
from pettingzoo import AECEnv

from ..core.config import Perturbation, SimConfig
from ..core.errors import InputError
from ..core.model import Instance
from ..core.observation import ObservationBuilder, feature_spec
from ..core.schedule import Schedule
from ..core.simulator import Simulator
from ..core.view import DONE

ENV_ID = "hetuav_v0"


def env(**kwargs: Any) -> "HetuavEnv":
    """PettingZoo-style constructor: ``hetuav_v0.env(instance_fn=...)``."""
    return HetuavEnv(**kwargs)


class HetuavEnv(AECEnv):
    metadata = {"name": ENV_ID, "render_modes": ["ansi", "human"], "is_parallelizable": False}

    def __init__(self, instance_fn: Callable[[int], Instance] | Instance, sim_config: SimConfig | None = None,
                 perturbation: Perturbation | None = None, window: int = 6, rollback_penalty: float = -0.5,
                 render_mode: str | None = None, time_scale: float = 1.0):
        super().__init__()
        if isinstance(instance_fn, Instance):
            fixed = instance_fn
            self.instance_fn: Callable[[int], Instance] = lambda seed: fixed
            probe = fixed
        elif callable(instance_fn):
            self.instance_fn = instance_fn
            probe = instance_fn(0)
            if not isinstance(probe, Instance):
                raise InputError("instance_fn", type(probe).__name__, "instance_fn(seed) must return an Instance")
        else:
            raise InputError("instance_fn", instance_fn, "must be an Instance or a function seed -> Instance")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise InputError("render_mode", render_mode, f"must be None or one of {self.metadata['render_modes']}")
        self.sim_config = sim_config
        self.perturbation = perturbation
        self.window = window
        self.time_scale = time_scale
        self.rollback_penalty = float(rollback_penalty)
        self.render_mode = render_mode
        self.features = feature_spec(probe)
        self.sizes = (probe.n, probe.p, probe.d, probe.dim)
        n, p = probe.n, probe.p
        self.possible_agents = [probe.uav_label(u) for u in range(n)]
        self.agent_name_mapping = {a: u for u, a in enumerate(self.possible_agents)}
        self._obs_space = self._make_obs_space(window)
        self.observation_spaces = {a: self._obs_space for a in self.possible_agents}
        self.action_spaces = {a: gymnasium.spaces.Discrete(p + 1) for a in self.possible_agents}
        # Validate window/time_scale now (the builder raises on bad values).
        ObservationBuilder(probe, window, time_scale)
        self._rng = np.random.default_rng()
        self.instance: Instance | None = None
        self.sim: Simulator | None = None
        self.builders: list[ObservationBuilder] = []
        self.episode_seed: int | None = None
        self._schedule: Schedule | None = None
        self.agents = []

    # ------------------------------------------------------------------ spaces
    def _make_obs_space(self, window: int) -> gymnasium.spaces.Dict:
        s, L = self.features, window
        Box = gymnasium.spaces.Box
        inf = np.inf
        t_low = np.zeros((L, s.task_rows, s.task_width), dtype=np.float32)
        t_high = np.full_like(t_low, inf)
        for c in range(s.dim):
            col = s.task_col(f"d{'xyz'[c]}")
            t_low[..., col], t_high[..., col] = -1.0, 1.0
        t_high[..., s.task_col("done")] = 1.0
        u_low = np.zeros((L, s.uav_rows, s.uav_width), dtype=np.float32)
        u_high = np.full_like(u_low, inf)
        u_high[..., :s.d] = 1.0
        for c in range(s.dim):
            for name in (f"d{'xyz'[c]}", f"td{'xyz'[c]}"):
                col = s.uav_col(name)
                u_low[..., col], u_high[..., col] = -1.0, 1.0
        u_high[..., s.uav_col("executing")] = 1.0
        flag = lambda *shape: Box(0, 1, shape, dtype=np.bool_)  # noqa: E731
        return gymnasium.spaces.Dict({
            "tasks": Box(t_low, t_high, dtype=np.float32),
            "uavs": Box(u_low, u_high, dtype=np.float32),
            "mask": flag(L, s.task_rows),
            "task_visible": flag(L, s.task_rows),
            "uav_visible": flag(L, s.uav_rows),
            "frame_valid": flag(L),
            "action_mask": Box(0, 1, (s.task_rows,), dtype=np.int8),
        })

    def observation_space(self, agent: str) -> gymnasium.spaces.Space:
        return self.observation_spaces[agent]

    def action_space(self, agent: str) -> gymnasium.spaces.Space:
        return self.action_spaces[agent]

    # ------------------------------------------------------------------ episode
    def reset(self, seed: int | None = None, options: dict[str, Any] | None = None) -> None:
        if seed is not None:
            if not isinstance(seed, (int, np.integer)) or isinstance(seed, bool) or seed < 0:
                raise InputError("seed", seed, "must be an integer >= 0")
            self._rng = np.random.default_rng(int(seed))
            ep_seed = int(seed)
        else:
            ep_seed = int(self._rng.integers(0, 2**31 - 1))
        inst = self.instance_fn(ep_seed)
        if not isinstance(inst, Instance):
            raise InputError("instance_fn", type(inst).__name__, "instance_fn(seed) must return an Instance")
        got = (inst.n, inst.p, inst.d, inst.dim)
        if got != self.sizes:
            raise InputError("instance_fn", f"(n, p, d, dim) = {got}",
                             f"every instance of one env must have (n, p, d, dim) = {self.sizes} "
                             f"(instance_fn({ep_seed}) gave {inst.name or 'an instance'} with other sizes)")
        self.episode_seed = ep_seed
        if inst is not self.instance or len(self.builders) != inst.n:
            self.builders = [ObservationBuilder(inst, self.window, self.time_scale) for _ in range(inst.n)]
        else:
            for b in self.builders:
                b.reset()
        self.instance = inst
        self.sim = Simulator(inst, self.sim_config, self.perturbation, seed=ep_seed)
        self.sim.take_rollbacks()
        self._schedule = None
        self._empty_obs = self._to_dict(self.builders[0].empty())
        self._obs: dict[str, dict[str, np.ndarray]] = {}
        self.agents = self.possible_agents[:]
        self.rewards = {a: 0.0 for a in self.agents}
        self._cumulative_rewards = {a: 0.0 for a in self.agents}
        self.terminations = {a: False for a in self.agents}
        self.truncations = {a: False for a in self.agents}
        self.infos = {a: {"t": 0.0} for a in self.agents}
        self._skip_agent_selection = None
        if self.sim.done:  # cannot happen with a valid instance (every UAV decides at t = 0)
            self._finish()
        else:
            self._select()

    def _select(self) -> None:
        """Make the simulator's deciding UAV the selected agent and build its observation."""
        sim = self.sim
        u = sim.deciding
        agent = self.possible_agents[u]
        self.agent_selection = agent
        self._obs[agent] = self._to_dict(self.builders[u].build(sim.view(u)))

    @staticmethod
    def _to_dict(obs) -> dict[str, np.ndarray]:
        d = obs.as_dict()
        d["action_mask"] = obs.mask[-1].astype(np.int8)
        return d

    def observe(self, agent: str) -> dict[str, np.ndarray]:
        return self._obs.get(agent, self._empty_obs)

    def step(self, action: Any) -> None:
        agent = self.agent_selection
        if self.terminations[agent] or self.truncations[agent]:
            self._was_dead_step(action)
            return
        if action is None:
            raise InputError("action", None, f"{agent} is alive: None is only for agents that are done")
        if isinstance(action, np.ndarray) and action.shape == ():
            action = action.item()
        sim = self.sim
        sim.act(action)  # InputError on an illegal action; nothing has changed then
        self._cumulative_rewards[agent] = 0.0
        for a in self.agents:
            self.rewards[a] = 0.0
        rolled = sim.take_rollbacks()
        if rolled.any():
            for u in np.flatnonzero(rolled):
                self.rewards[self.possible_agents[u]] += self.rollback_penalty * float(rolled[u])
        t = float(sim.t)
        if sim.done:
            self._finish()
        else:
            for a in self.agents:
                self.infos[a]["t"] = t
            self._select()
        self._accumulate_rewards()
        if self.render_mode == "human":
            self.render()

    def _finish(self) -> None:
        sim = self.sim
        self._schedule = sched = sim.schedule(planner={"name": "env", "kind": "online", "settings": {}})
        m = sched.metrics
        r = -float(m["makespan"]) - float(m["ability_wastage"])
        truncated = bool(sim.timeout)
        for a in self.agents:
            u = self.agent_name_mapping[a]
            self.rewards[a] += r
            self.terminations[a] = not truncated
            self.truncations[a] = truncated
            self.infos[a] = {"t": float(sim.t), "makespan": float(m["makespan"]),
                             "ability_wastage": float(m["ability_wastage"]), "timeout": bool(sim.timeout),
                             "deadlock": bool(sim.deadlock), "rollbacks": int(sim.rollbacks[u])}
        self.agent_selection = self.agents[0]

    # ------------------------------------------------------------------ extras
    def schedule(self) -> Schedule:
        """The finished episode's schedule (with ``metrics``)."""
        if self._schedule is None:
            raise RuntimeError("the episode is not over (or reset was never called)")
        return self._schedule

    def render(self) -> str | None:
        if self.render_mode is None or self.sim is None:
            return None
        sim = self.sim
        done = int(np.sum(sim.task_status == DONE))
        line = (f"t={sim.t:.3f} deciding={sim.deciding} decisions={sim.decisions} "
                f"tasks_done={done}/{sim.inst.p} rollbacks={int(sim.rollbacks.sum())}"
                + (" END" if sim.done else ""))
        if self.render_mode == "human":
            print(line)
            return None
        return line

    def close(self) -> None:
        pass

    def __str__(self) -> str:
        return ENV_ID
