"""The offline planners' one timing model: when each UAV is free and where, when a coalition
can start, and what committing a task to it does.

It is the simulator's rule (``core.simulator``) at nominal speeds and durations: a task
starts when the UAVs present cover its requirement, so a coalition starts at its last
member's arrival and the others wait for it; the members execute for the task's duration
and are then free at the task's position; every UAV ends its mission flying home. Flight
times are distance / nominal speed (``rules.travel_time``), tabulated once per timeline.

Distances are computed pair by pair exactly as the simulator computes them, so a plan
followed unperturbed in plan mode takes exactly the planned times.

``CoalitionTimeline`` is the planned state of the fleet. Each UAV has an availability: the
time it is free (``ready``) and where (``loc``: a task, or its starting point). The start
is the bases at t = 0, or a ``StartState``: UAV u at ``uav_pos[u]``, free at
max(``uav_ready[u]``, ``t``); dead UAVs take nothing; only open tasks the alive fleet can
cover are to do (``todo``), the others are listed in ``uncoverable`` (the simulator fails
them at once). Commits append the task to each member's sequence, so the sequences are
sub-sequences of the commit order (deadlock-free in plan mode) and, per UAV, in increasing
planned start time.

Used by ``ha``, ``mmfa`` and ``cbba`` (they choose coalitions and commit them) and by the
priority-order decoder of ``dispatch``, ``ga`` and ``pso`` (``earliest_start``). Also the
argument checks they share: ``check_seed``, ``check_start``.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.model import Instance
from ..core.rules import travel_time
from ..core.simulator import StartState
from .base import Plan


# ---------------------------------------------------------------- argument checks
def check_seed(seed) -> int:
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError("seed", seed, "must be an integer >= 0")
    return int(seed)


def check_start(instance: Instance, start: StartState | None) -> None:
    """Shapes and values of a residual start state (None: the mission from its start);
    raises ``InputError`` naming the field."""
    if start is None:
        return
    if not isinstance(start, StartState):
        raise InputError("start", type(start).__name__, "expected a StartState or None")
    if isinstance(start.t, bool) or not isinstance(start.t, (int, float, np.integer, np.floating)) \
            or not math.isfinite(start.t) or start.t < 0:
        raise InputError("start.t", start.t, "must be a finite number >= 0")
    n, p = instance.n, instance.p
    for name, shape in (("uav_pos", (n, instance.dim)), ("uav_ready", (n,)), ("alive", (n,)), ("task_open", (p,))):
        a = np.asarray(getattr(start, name))
        if a.shape != shape:
            raise InputError(f"start.{name}", a.shape, f"expected shape {shape}")
    alive = np.asarray(start.alive, dtype=bool)
    for name in ("uav_pos", "uav_ready"):
        a = np.asarray(getattr(start, name), dtype=np.float64)[alive]
        if not np.all(np.isfinite(a)):
            raise InputError(f"start.{name}", a.tolist(), "values of alive UAVs must be finite")


# ---------------------------------------------------------------- the timing model
@dataclass(frozen=True)
class Commit:
    """One task committed to a coalition, with its planned times."""

    task: int
    members: tuple[int, ...]
    start: float
    end: float


def distance_table(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(F, T) distance from each point of ``src`` (F, dim) to each point of ``dst`` (T, dim),
    pair by pair as the simulator computes them (``rules.travel_time``, over the distinct
    points only; vectorised norms differ in the last bit for some pairs)."""
    us, si = np.unique(src, axis=0, return_inverse=True)
    ud, di = np.unique(dst, axis=0, return_inverse=True)
    table = np.array([[travel_time(a, b, 1.0) for b in ud] for a in us]).reshape(len(us), len(ud))
    return table[np.ix_(si.ravel(), di.ravel())]


def distance_pairs(src: np.ndarray, dst: np.ndarray) -> np.ndarray:
    """(F,) distance from ``src[i]`` to ``dst[i]`` (both (F, dim)), as in ``distance_table``."""
    return np.array([travel_time(a, b, 1.0) for a, b in zip(src, dst)], dtype=np.float64)


def _read_only(a: np.ndarray) -> np.ndarray:
    a.setflags(write=False)
    return a


class CoalitionTimeline:
    """Planned state of a fleet that commits whole coalitions, one task at a time (rules in
    the module docstring). ``copy`` gives an independent state that shares the flight tables."""

    def __init__(self, instance: Instance, start: StartState | None = None):
        check_start(instance, start)
        inst = instance
        self.inst = inst
        n, p = inst.n, inst.p
        if start is None:
            self.t0 = 0.0
            pos = np.array(inst.uav_base, dtype=np.float64)
            self.ready = np.zeros(n)                     # (n,) planned time each UAV is free
            self.alive = np.ones(n, dtype=bool)
            open_ = np.ones(p, dtype=bool)
        else:
            self.t0 = float(start.t)
            pos = np.array(start.uav_pos, dtype=np.float64)
            self.ready = np.maximum(np.asarray(start.uav_ready, dtype=np.float64), self.t0)
            self.alive = np.array(start.alive, dtype=bool)
            open_ = np.array(start.task_open, dtype=bool)
        self.start_pos = _read_only(pos)
        """(n, dim) each UAV's starting point."""
        self.loc = np.full(n, p, dtype=np.int64)
        """(n,) where each UAV is free: task id, or p for its starting point."""
        self.skills = inst.uav_skills
        fleet = self.skills[self.alive].sum(axis=0)
        coverable = np.all(inst.task_req <= fleet, axis=1)
        self.todo: list[int] = [int(j) for j in np.flatnonzero(open_ & coverable)]
        """Tasks to commit: open and coverable by the alive fleet, in id order."""
        self.uncoverable: list[int] = [int(j) for j in np.flatnonzero(open_ & ~coverable)]
        self.sequences: list[list[int]] = [[] for _ in range(n)]
        self.commits: list[Commit] = []
        self.skill_rows: list[tuple[int, ...]] = [tuple(int(x) for x in row) for row in self.skills]
        """Per UAV its skill vector (python ints, for the loops of coalition choice)."""
        self.req_rows: list[tuple[int, ...]] = [tuple(int(x) for x in row) for row in inst.task_req]
        self._needs = [[(k, r) for k, r in enumerate(req) if r] for req in self.req_rows]
        """Per task its (skill, units) with units > 0."""
        alive_ids = [int(u) for u in np.flatnonzero(self.alive)]
        self.contributors: list[list[int]] = [
            [u for u in alive_ids if any(self.skill_rows[u][k] and r[k] for k in range(inst.d))]
            for r in self.req_rows]
        """Per task the alive UAVs with at least one skill it needs, in id order."""
        self._ids = np.arange(n)
        self._flight_tables(pos)

    def _flight_tables(self, pos: np.ndarray) -> None:
        """``flight`` (n, p+1, p): flight time of UAV u from loc a (task a, or row p: its
        starting point) to task b; ``home`` (n, p+1): from loc a to u's base. Rows of the
        starting points of dead UAVs (whose positions may be unknown) are 0 and never read."""
        inst = self.inst
        n, p = inst.n, inst.p
        tp, base, speed = inst.task_pos, inst.uav_base, inst.uav_speed
        ok = self.alive
        start_dist = np.zeros((n, p))
        home_dist = np.zeros((n, p + 1))
        start_dist[ok] = distance_table(pos[ok], tp)
        home_dist[:, :p] = distance_table(tp, base).T
        home_dist[ok, p] = distance_pairs(pos[ok], base[ok])
        flight = np.empty((n, p + 1, p))
        flight[:, :p, :] = distance_table(tp, tp)[None, :, :] / speed[:, None, None]
        flight[:, p, :] = start_dist / speed[:, None]
        self.flight = _read_only(flight)
        self.home = _read_only(home_dist / speed[:, None])

    def copy(self) -> CoalitionTimeline:
        """An independent copy of the planned state (the flight tables are shared, read-only)."""
        other = copy.copy(self)
        other.ready = self.ready.copy()
        other.loc = self.loc.copy()
        other.todo = list(self.todo)
        other.sequences = [list(s) for s in self.sequences]
        other.commits = list(self.commits)
        return other

    # ---- availability and times ---------------------------------------------------
    @property
    def pos(self) -> np.ndarray:
        """(n, dim) where each UAV will be free."""
        at_task = self.loc < self.inst.p
        return np.where(at_task[:, None], self.inst.task_pos[np.minimum(self.loc, self.inst.p - 1)], self.start_pos)

    def _arrivals_any(self, j: int) -> np.ndarray:
        """(n,) free time + flight time to task j; meaningless for dead UAVs."""
        return self.ready + self.flight[self._ids, self.loc, j]

    def arrivals(self, j: int) -> np.ndarray:
        """(n,) earliest arrival time of each UAV at task j; inf for dead UAVs."""
        return np.where(self.alive, self._arrivals_any(j), np.inf)

    def return_times(self, j: int) -> np.ndarray:
        """(n,) flight time of each UAV from task j back to its base."""
        return self.home[:, j]

    def finish_times(self) -> np.ndarray:
        """(n,) planned time each alive UAV is home if it takes nothing more; nan for dead UAVs."""
        return np.where(self.alive, self.ready + self.home[self._ids, self.loc], np.nan)

    def makespan(self) -> float:
        """Planned makespan: the last alive UAV home (``t0`` when none is alive)."""
        f = self.finish_times()[self.alive]
        return float(max(self.t0, f.max())) if f.size else self.t0

    # ---- coalitions ---------------------------------------------------------------
    def covers(self, j: int, members) -> bool:
        """Whether ``members``' summed skills cover r_j."""
        members = tuple(members)
        rows = self.skill_rows
        for k, r in self._needs[j]:
            if sum(rows[u][k] for u in members) < r:
                return False
        return True

    def start_of(self, j: int, members, arrivals: np.ndarray | None = None) -> float:
        """Planned start of task j with coalition ``members``: its last member's arrival."""
        arr = self.arrivals(j) if arrivals is None else arrivals
        return float(arr[list(members)].max())

    def earliest_start(self, j: int, arrivals: np.ndarray | None = None) -> tuple[float, list[int]]:
        """(T, eligible): the earliest instant T at which the UAVs arrived at task j cover r_j,
        and the contributors there by T (arrival <= T), in arrival order (ties: id).

        Every coverage drawn from ``eligible`` starts at exactly T (the UAVs arrived strictly
        before T do not cover r_j); no other coalition starts j earlier."""
        arr = (self._arrivals_any(j) if arrivals is None else arrivals).tolist()  # contributors are alive
        cand = sorted([(arr[u], u) for u in self.contributors[j]])
        rem = list(self.req_rows[j])
        need = sum(rem)
        cut = 0
        for cut, (_, u) in enumerate(cand, start=1):  # shortest covering prefix -> T
            s = self.skill_rows[u]
            for k, r in enumerate(rem):
                if s[k] and r:
                    rem[k] -= 1
                    need -= 1
            if need == 0:
                break
        if need:
            raise ValueError(f"task {j}: the alive fleet does not cover {list(self.req_rows[j])}")
        T = cand[cut - 1][0]
        while cut < len(cand) and cand[cut][0] <= T:  # arrival ties at T are eligible too
            cut += 1
        return T, [u for _, u in cand[:cut]]

    def drop_redundant(self, j: int, members) -> list[int]:
        """``members`` (in the order to try them) without those the others make redundant: the
        result, sorted, is inclusion-minimal (no member can leave and the rest still cover r_j),
        so in the simulator the task cannot start before its last member is there."""
        keep = list(members)
        for u in members:
            rest = [w for w in keep if w != u]
            if self.covers(j, rest):
                keep = rest
        return sorted(keep)

    def minimal_coalition(self, j: int, members, arrivals: np.ndarray | None = None) -> list[int]:
        """``members`` without the UAVs the others make redundant, latest arrival first (ties:
        highest id first)."""
        arr = self.arrivals(j) if arrivals is None else arrivals
        return self.drop_redundant(j, sorted({int(u) for u in members}, key=lambda u: (-arr[u], -u)))

    def greedy_coalition(self, j: int, key: np.ndarray, members=()) -> list[int]:
        """A minimal coalition for task j: ``members``, then alive UAVs in increasing ``key``
        (ties: id) while they still add a missing skill unit. Always covers a coverable task."""
        members = sorted({int(u) for u in members})
        missing = self.inst.task_req[j] - self.skills[members].sum(axis=0)
        for u in np.lexsort((self._ids, key)):
            if np.all(missing <= 0):
                break
            if not self.alive[u] or u in members:
                continue
            if np.any((self.skills[u] > 0) & (missing > 0)):
                members.append(int(u))
                missing = missing - self.skills[u]
        return self.minimal_coalition(j, members)

    def commit(self, j: int, members, arrivals: np.ndarray | None = None) -> Commit:
        """Commit task j to ``members`` (must cover r_j; redundant ones are dropped, latest
        arrival first): it starts at its last member's arrival, and the members are free at
        its end, at its position."""
        arr = self.arrivals(j) if arrivals is None else arrivals
        members = self.minimal_coalition(j, members, arr)
        if not self.covers(j, members):
            raise ValueError(f"task {j}: coalition {members} does not cover {list(self.req_rows[j])}")
        return self.book(j, members, self.start_of(j, members, arr))

    def book(self, j: int, members: list[int], start: float) -> Commit:
        """``commit`` without its checks, for a caller that has them already: ``members`` a
        minimal coalition (sorted) and ``start`` its last member's arrival (``earliest_start``
        and ``drop_redundant`` give both)."""
        end = start + float(self.inst.task_dur[j])
        self.ready[members] = end
        self.loc[members] = j
        for u in members:
            self.sequences[u].append(j)
        c = Commit(j, tuple(members), start, end)
        self.commits.append(c)
        self.todo.remove(j)
        return c

    def plan(self, info: dict) -> Plan:
        """The sequences, with the planned makespan and the left-out tasks recorded in ``info``."""
        info = {"planned_makespan": self.makespan(), "uncoverable": list(self.uncoverable),
                "unplanned": list(self.todo), **info}
        return Plan([list(s) for s in self.sequences], info)
