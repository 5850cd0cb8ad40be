"""The CP-SAT model alone: one ``CpModel`` built from the residual problem
(``cpsat_residual``), its variables, constraints and objective as ``planners/cpsat.py``
states them; ``add_hint`` warm-starts it and ``extract`` reads a solution back. The planner
(``cpsat.CpSatPlanner``) builds it, hints it and runs the solver."""

from __future__ import annotations

from typing import Any

from ..core.model import Instance
from .cpsat_residual import _no_task_makespan, _Residual, _Solution


# ---------------------------------------------------------------------- model
class _Model:
    """The CP-SAT model of ``planners/cpsat.py``'s docstring, with handles for hints and extraction."""

    def __init__(self, inst: Instance, res: _Residual, minimal_coalitions: bool, upper: int | None = None):
        """``upper``: a makespan known to be feasible (the hint's), the horizon if smaller."""
        from ortools.sat.python import cp_model

        self.inst = inst
        self.res = res
        self.lex: dict[tuple[int, int], list[tuple[int, Any]]] = {}  # (u, v) -> [(task, prefix-equal literal)]
        m = self.m = cp_model.CpModel()
        uavs, tasks, dur = res.uavs, res.tasks, res.dur
        lb = _no_task_makespan(res)
        tt_max = max([int(a.max()) for a in res.tt_tasks.values()]
                     + [v for u in uavs for v in res.tt_start[u].values()]
                     + [v for u in uavs for v in res.tt_home[u].values()] + [0])
        # A feasible makespan: the whole fleet doing every task one after another. A tight
        # horizon matters: the LP relaxes each enforced precedence with it as big-M.
        horizon = max(res.ready.values()) + sum(dur.values()) + (len(tasks) + 1) * tt_max + lb
        if upper is not None:
            horizon = max(lb, min(horizon, int(upper)))
        self.horizon = horizon
        self.makespan = m.NewIntVar(lb, horizon, "makespan")
        self.static_bound = lb  # ticks: the bound known before search (with the per-task bounds below)
        self.S = {}
        for j in tasks:
            # For each skill k, r[j, k] UAVs with skill k arrive before S[j] and fly home after
            # the task: the r-th earliest arrival and the r-th shortest flight home bound S[j].
            earliest, home = 0, 0
            for k, r in enumerate(inst.task_req[j]):
                if r > 0:
                    have = [u for u in uavs if j in res.tt_start[u] and inst.uav_skills[u, k]]
                    earliest = max(earliest, sorted(res.ready[u] + res.tt_start[u][j] for u in have)[r - 1])
                    home = max(home, sorted(res.tt_home[u][j] for u in have)[r - 1])
            latest = horizon - dur[j] - home
            self.S[j] = m.NewIntVar(earliest, max(earliest, latest), f"S{j}")
            m.Add(self.makespan >= self.S[j] + dur[j] + home)
            self.static_bound = max(self.static_bound, earliest + dur[j] + home)
        self.x: dict[tuple[int, int], Any] = {}
        self.arc: dict[tuple[int, int, int], Any] = {}  # (u, i, j), -1 = depot
        self.idle: dict[int, Any] = {}
        for u in uavs:
            self._route(u)
        # coverage
        for j in tasks:
            for k, r in enumerate(inst.task_req[j]):
                if r > 0:
                    m.Add(sum(self.x[(u, j)] for u in uavs if (u, j) in self.x and inst.uav_skills[u, k]) >= int(r))
        if minimal_coalitions:
            self._minimal()
        self._symmetry()
        m.Minimize(self.makespan)

    def _route(self, u: int) -> None:
        res, m = self.res, self.m
        cand = res.cand[u]
        node = {j: k + 1 for k, j in enumerate(cand)}
        arcs = []
        idle = m.NewBoolVar(f"idle{u}")
        self.idle[u] = idle
        arcs.append((0, 0, idle))
        load_terms = []
        tt = res.tt_tasks[float(self.inst.uav_speed[u])]
        for j in cand:
            x = m.NewBoolVar(f"x{u}_{j}")
            self.x[(u, j)] = x
            arcs.append((node[j], node[j], x.Not()))
            m.AddImplication(x, idle.Not())
            q = res.dur[j]
            a = m.NewBoolVar(f"a{u}_d_{j}")
            self.arc[(u, -1, j)] = a
            arcs.append((0, node[j], a))
            m.Add(self.S[j] >= res.ready[u] + res.tt_start[u][j]).OnlyEnforceIf(a)
            b = m.NewBoolVar(f"a{u}_{j}_d")
            self.arc[(u, j, -1)] = b
            arcs.append((node[j], 0, b))
            m.Add(self.makespan >= self.S[j] + q + res.tt_home[u][j]).OnlyEnforceIf(b)
            # redundant (triangle inequality): a member is there after flying straight, and gets home
            m.Add(self.S[j] >= res.ready[u] + res.tt_start[u][j]).OnlyEnforceIf(x)
            m.Add(self.makespan >= self.S[j] + q + res.tt_home[u][j]).OnlyEnforceIf(x)
            load_terms += [res.tt_start[u][j] * a, res.tt_home[u][j] * b, q * x]
        for i in cand:
            for j in cand:
                if i == j:
                    continue
                c = m.NewBoolVar(f"a{u}_{i}_{j}")
                self.arc[(u, i, j)] = c
                arcs.append((node[i], node[j], c))
                w = res.dur[i] + int(tt[i, j])
                m.Add(self.S[j] >= self.S[i] + w).OnlyEnforceIf(c)
                load_terms.append(int(tt[i, j]) * c)
        m.AddCircuit(arcs)
        # a UAV's mission time is at least its flights plus its tasks; unconditional (an idle
        # UAV has no arcs and no tasks), so the LP sees it without a big-M
        m.Add(self.makespan >= res.ready[u] + sum(load_terms))

    def _minimal(self) -> None:
        res, m, skills = self.res, self.m, self.inst.uav_skills
        for j in res.tasks:
            tight = {}  # skill k -> the coalition supplies exactly r[j, k] of it
            for k, r in enumerate(self.inst.task_req[j]):
                if r > 0:
                    t = m.NewBoolVar(f"tight{j}_{k}")
                    tight[k] = t
                    m.Add(sum(self.x[(u, j)] for u in res.uavs if (u, j) in self.x and skills[u, k])
                          <= int(r)).OnlyEnforceIf(t)
            for u in res.uavs:
                if (u, j) in self.x:
                    m.AddBoolOr([tight[k] for k in tight if skills[u, k]]).OnlyEnforceIf(self.x[(u, j)])

    def _symmetry(self) -> None:
        """x[u, .] >=_lex x[v, .] for consecutive interchangeable UAVs u < v."""
        res, m = self.res, self.m
        for group in res.groups:
            group = sorted(group)
            for u, v in zip(group, group[1:]):
                cols = [j for j in res.tasks if (u, j) in self.x]  # same candidates: same type
                eq = None  # the rows are equal on the columns before this one (None = True)
                lits = self.lex[(u, v)] = []
                for j in cols:
                    xu, xv = self.x[(u, j)], self.x[(v, j)]
                    if eq is None:
                        m.Add(xu >= xv)
                    else:
                        m.Add(xu >= xv).OnlyEnforceIf(eq)
                    nxt = m.NewBoolVar(f"lex{u}_{v}_{j}")
                    # nxt <=> eq and xu == xv. Under eq, xu >= xv: equal means not xu, or xv.
                    not_eq = [] if eq is None else [eq.Not()]
                    m.AddBoolOr(not_eq + [xu, nxt])
                    m.AddBoolOr(not_eq + [xv.Not(), nxt])
                    m.AddBoolOr([nxt.Not(), xu.Not(), xv])
                    if eq is not None:
                        m.AddImplication(nxt, eq)
                    lits.append((j, nxt))
                    eq = nxt

    # ------------------------------------------------------------------ hint / extract
    def add_hint(self, sol: _Solution) -> None:
        m = self.m
        m.ClearHints()
        for (u, j), x in self.x.items():
            m.AddHint(x, int(j in sol.routes.get(u, [])))
        used_arcs = set()
        for u, seq in sol.routes.items():
            stops = [-1] + list(seq) + [-1]
            if seq:
                used_arcs.update((u, a, b) for a, b in zip(stops, stops[1:]))
        for key, lit in self.arc.items():
            m.AddHint(lit, int(key in used_arcs))
        for u, lit in self.idle.items():
            m.AddHint(lit, int(not sol.routes.get(u)))
        for j, s in self.S.items():
            m.AddHint(s, int(sol.start[j]))
        m.AddHint(self.makespan, int(sol.makespan))
        self._hint_lex(sol)

    def _hint_lex(self, sol: _Solution) -> None:
        """Hint the auxiliary prefix-equality literals of the symmetry breaking too."""
        for (u, v), lits in self.lex.items():
            eq = True
            for j, lit in lits:
                eq = eq and ((j in sol.routes[u]) == (j in sol.routes[v]))
                self.m.AddHint(lit, int(eq))

    def extract(self, solver) -> _Solution:
        res = self.res
        start = {j: int(solver.Value(s)) for j, s in self.S.items()}
        routes = {}
        for u in res.uavs:
            seq = [j for j in res.cand[u] if solver.BooleanValue(self.x[(u, j)])]
            routes[u] = sorted(seq, key=lambda j: (start[j], j))
        return _Solution(routes, start, int(solver.Value(self.makespan)))
