"""The one observation builder (paper section 4.1.1), for training and for the ROS UAV nodes.

It reads only a ``UavView`` (what one UAV knows when it decides), never the simulator, so
the environment (``env.py``, from ``sim.view()``) and a UAV node (from the broadcasts it
received) build identical observations from identical views.

One ``ObservationBuilder`` keeps ONE UAV's history: its own last ``window`` (L, 6 in the
paper) decision frames. A UAV node holds one; the environment holds one per UAV. Each
``build(view)`` call is one decision: it appends the frame of ``view`` and returns the
stacked window, oldest first, newest (the current decision) last. At the episode start
the missing older frames are all zero and ``frame_valid`` False.

Observation (``Observation``, numpy arrays, float32 features and bool flags)::

    tasks        (L, p+1, 2d+dim+4) float32   row 0 = own base, row k = task k-1
    uavs         (L, n,   d+4+2dim) float32   row j = UAV j (the observer included)
    mask         (L, p+1) bool                decision mask of each frame (newest = view.mask)
    task_visible (L, p+1) bool                row 0 always; tasks open, running or done
    uav_visible  (L, n)   bool                UAV not failed
    frame_valid  (L,)     bool                the frame exists (False = padding at episode start)

Task row columns (``TASK_COLUMNS``; p rows, one per task, after the base row 0):

    =================  ====================================================================
    columns            meaning
    =================  ====================================================================
    0 .. d-1           ``req``: initial requirement r_m (integers as floats)
    d .. 2d-1          ``rem``: remaining requirement r_m - v_C (paper r_tm): an OPEN task's
                       ``view.task_remaining`` (requirement minus the skills pre-locked on it,
                       floored at 0); 0 for a running or done task (its coalition covers it)
    2d .. 2d+dim-1     ``dx, dy[, dz]``: task position minus the observer's position
    2d+dim             ``t_exec``: an OPEN task's nominal duration q; a RUNNING task's
                       remaining execution time (``view.task_rem_exec``) instead, which is
                       what a deciding UAV can use; 0 for a done task
    2d+dim+1           ``t_flight``: estimated flight time from the observer to the task at
                       the observer's nominal speed (``rules.flight_times``)
    2d+dim+2           ``done``: 1 if the task is done
    2d+dim+3           ``t_gather``: an OPEN task's time until the UAVs pre-locked on it are
                       all there: the longest remaining flight time (nominal) of the alive
                       UAVs targeting it (0 for those already waiting there; 0 when none
                       is pre-locked, and for a task not open)
    =================  ====================================================================

    Row 0 (the observer's own base, the target of action 0): req, rem, t_exec, done = 0;
    only ``dx..`` (base minus own position) and ``t_flight`` (to the base) are set.
    Hidden tasks (``HIDDEN``, not appeared yet), tasks failed as uncoverable
    (``TASK_FAILED``) and cancelled ones (``CANCELLED``), both out of the mission, are
    all-zero rows with ``task_visible`` False.

UAV row columns (``UAV_COLUMNS``; n rows, UAV j in row j):

    =================  ====================================================================
    columns            meaning
    =================  ====================================================================
    0 .. d-1           ``skill``: skill vector v_j
    d                  ``rem_exec``: remaining execution time of its task (0 unless executing)
    d+1                ``rem_flight``: remaining flight time at nominal speed (0 unless flying)
    d+2                ``waiting``: time waited so far at its task (0 unless waiting)
    d+3 .. d+3+dim-1   ``dx, dy[, dz]``: UAV j's position minus the observer's position
    d+3+dim            ``executing``: 1 if UAV j is executing a task (state EXECUTING with a
                       task target; a UAV just freed at a finished task is 0)
    d+4+dim .. +dim-1  ``tdx, tdy[, tdz]``: UAV j's target minus the observer's position: the
                       task it heads to, waits at or executes, or its own base (heading
                       home, at base, no target). This is the "target coordinates" every UAV
                       broadcasts (paper section 3); with ``t_gather`` it tells which UAVs a
                       task's coalition is waiting for and when they arrive.
    =================  ====================================================================

    Failed UAVs are all-zero rows with ``uav_visible`` False. The observer's own row is
    visible, with zero relative coordinates.

Units: raw instance units by default (positions in area units of [0, 1]^dim, times in the
instance's time unit). ``time_scale`` (default 1.0) divides every time column (``t_exec``,
``t_flight``, ``t_gather``, ``rem_exec``, ``rem_flight``, ``waiting``), e.g. ``time_scale=10`` to bring
typical values near 1; coordinates and requirements are never scaled.

Frames hold no NaN or infinity as long as the view's numbers are finite (the simulator's
always are). Returned arrays are fresh: a later ``build`` never changes an earlier
observation, so observations can be stored in a rollout buffer as they are. The four flag
arrays of one observation are views of one bool buffer (not C-contiguous; use
``np.ascontiguousarray`` where a consumer needs contiguous memory).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .errors import InputError
from .model import Instance
from .rules import flight_times
from .view import DONE, EXECUTING, FAILED, OPEN, RUNNING, UavView

DEFAULT_WINDOW = 6
"""L of section 4.1.1 (and 5.2.2)."""

# Lookup tables indexed by task status (HIDDEN, OPEN, RUNNING, DONE, TASK_FAILED, CANCELLED).
_TASK_VISIBLE = np.array([False, True, True, True, False, False])


@dataclass(frozen=True)
class FeatureSpec:
    """Row counts and column layout of the observation of an instance (see the module doc)."""

    n: int
    p: int
    d: int
    dim: int
    task_rows: int
    """p + 1 (row 0 = own base)."""
    task_width: int
    """2d + dim + 4."""
    uav_rows: int
    """n."""
    uav_width: int
    """d + 4 + 2 dim."""
    task_columns: tuple[str, ...]
    uav_columns: tuple[str, ...]

    def task_col(self, name: str) -> int:
        return self.task_columns.index(name)

    def uav_col(self, name: str) -> int:
        return self.uav_columns.index(name)

    def shapes(self, window: int = DEFAULT_WINDOW) -> dict[str, tuple[int, ...]]:
        """Array shapes of an ``Observation`` with this window."""
        return {
            "tasks": (window, self.task_rows, self.task_width),
            "uavs": (window, self.uav_rows, self.uav_width),
            "mask": (window, self.task_rows),
            "task_visible": (window, self.task_rows),
            "uav_visible": (window, self.uav_rows),
            "frame_valid": (window,),
        }


_AXES = ("x", "y", "z")


def feature_spec(instance: Instance) -> FeatureSpec:
    """The observation layout of ``instance``: per-row widths and column names.

    Task row (width 2d + dim + 4): ``req_0..req_{d-1}, rem_0..rem_{d-1}, dx, dy[, dz],
    t_exec, t_flight, done, t_gather``. UAV row (width d + 4 + 2 dim): ``skill_0..skill_{d-1},
    rem_exec, rem_flight, waiting, dx, dy[, dz], executing, tdx, tdy[, tdz]``. Meanings:
    module docstring.
    """
    d, dim = instance.d, instance.dim
    axes = tuple(f"d{a}" for a in _AXES[:dim])
    task_cols = (tuple(f"req_{k}" for k in range(d)) + tuple(f"rem_{k}" for k in range(d)) + axes
                 + ("t_exec", "t_flight", "done", "t_gather"))
    uav_cols = (tuple(f"skill_{k}" for k in range(d)) + ("rem_exec", "rem_flight", "waiting") + axes + ("executing",)
                + tuple(f"t{a}" for a in axes))
    return FeatureSpec(n=instance.n, p=instance.p, d=d, dim=dim, task_rows=instance.p + 1,
                       task_width=len(task_cols), uav_rows=instance.n, uav_width=len(uav_cols),
                       task_columns=task_cols, uav_columns=uav_cols)


@dataclass
class Observation:
    """One UAV's stacked observation window (module docstring). Newest frame last."""

    tasks: np.ndarray
    uavs: np.ndarray
    mask: np.ndarray
    task_visible: np.ndarray
    uav_visible: np.ndarray
    frame_valid: np.ndarray

    FIELDS = ("tasks", "uavs", "mask", "task_visible", "uav_visible", "frame_valid")

    def as_dict(self) -> dict[str, np.ndarray]:
        return {"tasks": self.tasks, "uavs": self.uavs, "mask": self.mask, "task_visible": self.task_visible,
                "uav_visible": self.uav_visible, "frame_valid": self.frame_valid}

    @property
    def action_mask(self) -> np.ndarray:
        """(p+1,) bool: the current decision's mask."""
        return self.mask[-1]


class ObservationBuilder:
    """Builds one UAV's observations from its ``UavView``s, keeping its last ``window`` frames.

    ``build(view)`` = one decision of that UAV. The UAV is fixed by the first view after
    construction or ``reset()``; a view of another UAV raises ``InputError``.
    """

    def __init__(self, instance: Instance, window: int = DEFAULT_WINDOW, time_scale: float = 1.0):
        if not isinstance(window, (int, np.integer)) or isinstance(window, bool) or window < 1:
            raise InputError("window", window, "must be an integer >= 1")
        if not isinstance(time_scale, (int, float)) or isinstance(time_scale, bool) or not np.isfinite(time_scale) \
                or time_scale <= 0:
            raise InputError("time_scale", time_scale, "must be a finite number > 0")
        self.window = int(window)
        self.time_scale = float(time_scale)
        self._set_instance(instance)
        self.reset()

    def _set_instance(self, instance: Instance) -> None:
        """The layout and the static data of ``instance``."""
        self.instance = instance
        self.spec = feature_spec(instance)
        s = self.spec
        d, dim = s.d, s.dim
        inv = 1.0 / self.time_scale
        # Column positions.
        self._c_rem = slice(d, 2 * d)
        self._c_tpos = slice(2 * d, 2 * d + dim)
        self._c_texec = 2 * d + dim
        self._c_tflight = 2 * d + dim + 1
        self._c_done = 2 * d + dim + 2
        self._c_tgather = 2 * d + dim + 3
        self._c_utime = slice(d, d + 3)
        self._c_upos = slice(d + 3, d + 3 + dim)
        self._c_uexec = d + 3 + dim
        self._c_utgt = slice(d + 4 + dim, d + 4 + 2 * dim)
        # Static, per instance (float64 for the arithmetic; frames are float32).
        self._task_pos = np.asarray(instance.task_pos, dtype=np.float64)
        self._task_dur_s = np.asarray(instance.task_dur, dtype=np.float64) * inv
        self._base = np.asarray(instance.uav_base, dtype=np.float64)
        self._inv = inv
        # Static part of a task frame: requirements (rows 1..p), zero elsewhere.
        self._task_static = np.zeros((s.task_rows, s.task_width), dtype=np.float32)
        self._task_static[1:, :d] = instance.task_req
        self._skills = np.asarray(instance.uav_skills, dtype=np.float32)
        # The four flag arrays of a window live in one bool buffer (one shift per build).
        r = s.task_rows
        self._flag_offsets = (0, r, 2 * r, 2 * r + s.uav_rows, 2 * r + s.uav_rows + 1)

    def grow(self, instance: Instance) -> None:
        """Tasks were requested at run time: ``instance`` is this builder's with tasks appended
        (``Instance.extends``). The history is kept; in the frames built before, the new
        tasks' rows are all zero, not visible and masked, as a task not yet appeared."""
        if not instance.extends(self.instance):
            raise InputError("view.instance", instance.name, "not the builder's instance with tasks appended; "
                                                             "make a new ObservationBuilder")
        old, old_flags, r0 = self._last, self._flags, self.spec.task_rows
        o0 = self._flag_offsets
        self._set_instance(instance)
        obs, flags = self._empty()
        o, n = self._flag_offsets, self.spec.uav_rows
        obs.tasks[:, :r0] = old.tasks
        obs.uavs[...] = old.uavs
        flags[:, o[0]:o[0] + r0] = old_flags[:, o0[0]:o0[1]]
        flags[:, o[1]:o[1] + r0] = old_flags[:, o0[1]:o0[2]]
        flags[:, o[2]:o[2] + n] = old_flags[:, o0[2]:o0[3]]
        flags[:, o[3]] = old_flags[:, o0[3]]
        self._last, self._flags = obs, flags

    # ------------------------------------------------------------------ state
    def reset(self) -> None:
        """Forget the history (new episode)."""
        self.uav: int | None = None
        self.frames = 0
        """Decisions built since the last reset."""
        self._last, self._flags = self._empty()

    def empty(self) -> Observation:
        """An all-zero observation (no valid frame), e.g. for a UAV that has not decided yet."""
        return self._empty()[0]

    def _empty(self) -> tuple[Observation, np.ndarray]:
        s, L = self.spec, self.window
        flags = np.zeros((L, self._flag_offsets[4]), dtype=bool)
        mask, task_visible, uav_visible, frame_valid = self._split_flags(flags)
        return Observation(
            tasks=np.zeros((L, s.task_rows, s.task_width), dtype=np.float32),
            uavs=np.zeros((L, s.uav_rows, s.uav_width), dtype=np.float32),
            mask=mask, task_visible=task_visible, uav_visible=uav_visible, frame_valid=frame_valid,
        ), flags

    def _split_flags(self, flags: np.ndarray) -> tuple[np.ndarray, ...]:
        """Views of the one flag buffer: mask, task_visible, uav_visible, frame_valid."""
        o = self._flag_offsets
        return flags[:, :o[1]], flags[:, o[1]:o[2]], flags[:, o[2]:o[3]], flags[:, o[3]]

    @property
    def last(self) -> Observation:
        """The observation returned by the last ``build`` (``empty()`` before any)."""
        return self._last

    # ------------------------------------------------------------------ build
    def build(self, view: UavView) -> Observation:
        """Append the frame of ``view`` (one decision of this builder's UAV); return the window."""
        if view.instance is not self.instance:
            if view.instance.p > self.spec.p:
                self.grow(view.instance)
            else:
                self._check_instance(view.instance)
        u = int(view.uav)
        if self.uav is None:
            if not 0 <= u < self.spec.n:
                raise InputError("view.uav", u, f"must be in [0, {self.spec.n})")
            self.uav = u
        elif u != self.uav:
            raise InputError("view.uav", u, f"this builder keeps the history of uav_{self.uav}; "
                                            "use one builder per UAV (or reset() it)")
        prev = self._last
        s = self.spec
        pos = view.uav_pos[u]
        flight = flight_times(self.instance, u, pos) * self._inv  # base, then each task

        # ---- tasks
        tasks = np.empty_like(prev.tasks)
        tasks[:-1] = prev.tasks[1:]
        f = tasks[-1]
        f[...] = self._task_static
        st = view.task_status
        open_ = st == OPEN
        vis = _TASK_VISIBLE[st]
        delta = self._task_pos - pos
        ft = f[1:]
        ft[:, self._c_rem] = view.task_remaining * open_[:, None]
        ft[:, self._c_tpos] = delta
        running = st == RUNNING
        if running.any():
            ft[:, self._c_texec] = np.where(open_, self._task_dur_s, view.task_rem_exec * (self._inv * running))
        else:
            ft[:, self._c_texec] = self._task_dur_s * open_
        ft[:, self._c_tflight] = flight[1:]
        ft[:, self._c_done] = st == DONE
        tgt = view.uav_target
        tgt0 = np.maximum(tgt, 0)  # NO_TARGET (-1) indexes task 0; masked out by on_task
        alive = view.uav_state != FAILED
        on_task = alive & (tgt >= 0)
        on_open = on_task & open_[tgt0]
        if on_open.any():
            gather = np.zeros(s.p, dtype=np.float64)
            np.maximum.at(gather, tgt[on_open], np.asarray(view.uav_rem_flight, dtype=np.float64)[on_open])
            ft[:, self._c_tgather] = gather * self._inv
        all_vis = vis.all()
        if not all_vis:
            ft[~vis] = 0.0
        bdelta = self._base[u] - pos
        f[0, self._c_tpos] = bdelta
        f[0, self._c_tflight] = flight[0]

        # ---- UAVs
        uavs = np.empty_like(prev.uavs)
        uavs[:-1] = prev.uavs[1:]
        g = uavs[-1]
        us = view.uav_state
        g[:, :s.d] = self._skills
        times = g[:, self._c_utime]
        times[:, 0] = view.uav_rem_exec
        times[:, 1] = view.uav_rem_flight
        times[:, 2] = view.uav_waiting
        if self._inv != 1.0:
            times *= self._inv
        g[:, self._c_upos] = view.uav_pos - pos
        g[:, self._c_uexec] = (us == EXECUTING) & (tgt >= 0)
        g[:, self._c_utgt] = np.where(on_task[:, None], self._task_pos[tgt0], self._base) - pos
        all_alive = alive.all()
        if not all_alive:
            g[~alive] = 0.0

        # ---- flags: one bool buffer (L, 2(p+1) + n + 1), split into views
        flags = np.empty_like(self._flags)
        flags[:-1] = self._flags[1:]
        fl = flags[-1]
        o = self._flag_offsets
        fl[:o[1]] = view.mask
        fl[o[1]] = True
        fl[o[1] + 1:o[2]] = vis
        fl[o[2]:o[3]] = alive
        fl[o[3]] = True
        self._flags = flags
        mask, task_visible, uav_visible, frame_valid = self._split_flags(flags)

        self.frames += 1
        self._last = obs = Observation(tasks, uavs, mask, task_visible, uav_visible, frame_valid)
        return obs

    def _check_instance(self, inst: Instance) -> None:
        s = self.spec
        got = (inst.n, inst.p, inst.d, inst.dim)
        if got != (s.n, s.p, s.d, s.dim):
            raise InputError("view.instance", got, f"(n, p, d, dim) differ from the builder's {(s.n, s.p, s.d, s.dim)}")
        same = (np.array_equal(inst.task_pos, self._task_pos) and np.array_equal(inst.task_req, self.instance.task_req)
                and np.array_equal(inst.task_dur, self.instance.task_dur) and np.array_equal(inst.uav_base, self._base)
                and np.array_equal(inst.uav_skills, self.instance.uav_skills)
                and np.array_equal(inst.uav_speed, self.instance.uav_speed))
        if not same:
            raise InputError("view.instance", inst.name, "not the builder's instance (its data differ); "
                                                         "make a new ObservationBuilder")
        self.instance = inst  # same data: accept it from now on without checking again
