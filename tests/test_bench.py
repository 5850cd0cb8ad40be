"""The benchmark harness (``hetuav bench``) and re-planning under perturbations."""

from __future__ import annotations

import csv
from pathlib import Path

import numpy as np
import pytest

from hetuav_ros.bench.cli import add_bench_parser
from hetuav_ros.bench.results import COLUMNS, compute_gaps, read_results, write_results
from hetuav_ros.bench.sweep import RunSpec, run_sweep
from hetuav_ros.core.config import Perturbation, SimConfig
from hetuav_ros.core.instance_io import instance_digest, load_instance
from hetuav_ros.core.metrics import METRIC_KEYS
from hetuav_ros.core.simulator import Simulator
from hetuav_ros.core import testsets
from hetuav_ros.core.validate import validate_schedule
from hetuav_ros.planners.base import OfflinePlanner, OnlinePlanner, Plan, register
from hetuav_ros.planners.follow import PlanFollower
from hetuav_ros.planners.replan import ReplanningFollower, run_episode_replanning


# ---- tiny planners of the tests ---------------------------------------------------------------
@register("bench_test_first_fit")
class FirstFit(OfflinePlanner):
    """Tasks in id order; each gets the lowest-id alive UAVs that still add a needed skill.
    Minimal coalitions, one global order (so no deadlock), and a failure leaves partners waiting."""

    name = "bench_test_first_fit"

    def __init__(self) -> None:
        self.starts: list = []

    def plan(self, instance, seed, start=None):
        self.starts.append(start)
        n, p = instance.n, instance.p
        open_ = np.ones(p, bool) if start is None else np.asarray(start.task_open)
        alive = np.ones(n, bool) if start is None else np.asarray(start.alive)
        sequences: list[list[int]] = [[] for _ in range(n)]
        for j in np.flatnonzero(open_):
            need = instance.task_req[j].copy()
            for u in np.flatnonzero(alive):
                if (need * instance.uav_skills[u]).any():
                    sequences[u].append(int(j))
                    need = np.maximum(need - instance.uav_skills[u], 0)
        return Plan(sequences, info={"lower_bound": 1.0})


@register("bench_test_boom")
class Boom(OnlinePlanner):
    name = "bench_test_boom"

    def decide(self, view):
        raise RuntimeError("boom at the first decision")


def bench(*argv: str) -> int:
    """``hetuav bench ARGV``: through ``hetuav_ros.cli.main`` once it registers the
    sub-command, else through a parser of the same kind with only ``bench``."""
    from hetuav_ros import cli

    if "bench" in cli.build_parser().commands:
        return cli.main(["bench", *argv])
    parser = cli._Parser(prog="hetuav")
    add_bench_parser(parser.add_subparsers(dest="command", required=True))
    try:
        args = parser.parse_args(["bench", *argv])
    except SystemExit as e:
        return e.code
    return args.func(args)


def rows_of(path):
    with open(path, newline="") as f:
        return list(csv.DictReader(f))


# ---- the sweep ----------------------------------------------------------------------------------
def test_smoke_run_writes_every_output_and_resumes(tmp_path, capsys):
    out = tmp_path / "bench"
    args = ["--scenarios", "S1", "--planners", "greedy", "random", "--instances", "2", "--jobs", "2",
            "--out", str(out), "--quiet", "--save-schedules"]
    assert bench(*args) == 0
    for name in ("results.csv", "summary.md", "makespan_box_S1.png", "gantt_S1_greedy.png", "gantt_S1_random.png"):
        assert (out / name).is_file() and (out / name).stat().st_size > 0, name
    assert len(list((out / "schedules").rglob("*.json"))) == 4
    with open(out / "results.csv", newline="") as f:
        header = next(csv.reader(f))
    assert header == list(COLUMNS)
    assert set(METRIC_KEYS) | {"solve_time", "valid", "error", "lower_bound", "gap_to_best", "gap_to_lb"} <= set(header)
    rows = rows_of(out / "results.csv")
    assert len(rows) == 4
    assert {(r["planner"], r["instance"]) for r in rows} == {(p, f"S1-00{k}") for p in ("greedy", "random")
                                                             for k in (0, 1)}
    for r in rows:
        assert r["valid"] == "True" and r["error"] == "" and r["problems"] == "0"
        assert float(r["makespan"]) > 0 and float(r["solve_time"]) >= 0
        assert r["success_rate"] == "1.0"
    summary = (out / "summary.md").read_text()
    assert "machine:" in summary and "| makespan |" in summary and "| solve_time |" in summary
    assert "greedy" in summary and "FAILURES" not in summary
    capsys.readouterr()

    # resume: nothing to do; a half-written last line (a killed sweep) is dropped
    with open(out / "results.csv", "a") as f:
        f.write("S1,S1-001,greedy,0,0.0,0.")
    assert bench(*args) == 0
    assert "(0 run now, 4 already in results.csv)" in capsys.readouterr().out
    assert rows_of(out / "results.csv") == rows
    # two more instances: only their runs are new
    args[args.index("--instances") + 1] = "3"
    assert bench(*args) == 0
    assert "(2 run now, 4 already in results.csv)" in capsys.readouterr().out
    assert len(rows_of(out / "results.csv")) == 6


def test_a_planner_that_raises_is_an_error_row_and_the_sweep_goes_on(tmp_path):
    path = str(testsets.testset_path("S1", 0))
    specs = [RunSpec("S1", 0, name, 0, instance_path=path, out_dir=str(tmp_path))
             for name in ("bench_test_boom", "greedy")]
    outcome = run_sweep(specs, tmp_path, jobs=2, progress=False, say=lambda line: None)
    by = {r["planner"]: r for r in read_results(tmp_path / "results.csv")}
    assert by["bench_test_boom"]["error"] == "RuntimeError: boom at the first decision"
    assert by["bench_test_boom"]["valid"] == "" and by["bench_test_boom"]["makespan"] == ""
    assert by["greedy"]["valid"] == "True" and by["greedy"]["error"] == ""
    assert len(outcome.errors) == 1
    assert "boom at the first decision" in (tmp_path / "errors.log").read_text()
    # through the CLI: exit 1 and a loud FAILURES section, the good runs still reported
    out = tmp_path / "cli"
    assert bench("--scenarios", "S1", "--planners", "greedy", "bench_test_boom", "--instances", "1",
                 "--jobs", "1", "--out", str(out), "--quiet") == 1
    assert "## FAILURES" in (out / "summary.md").read_text()
    assert (out / "gantt_S1_greedy.png").is_file()
    # errors count as done on resume, unless --retry-errors
    outcome = run_sweep(specs, tmp_path, jobs=1, progress=False, say=lambda line: None)
    assert outcome.skipped == 2
    outcome = run_sweep(specs, tmp_path, jobs=1, progress=False, retry_errors=True, say=lambda line: None)
    assert outcome.skipped == 1 and len(outcome.new) == 1


def _row(planner, instance, digest, makespan, **extra):
    row = {c: "" for c in COLUMNS}
    row.update(scenario="S1", instance=instance, instance_digest=digest, planner=planner, seed="0",
               failure_prob="0.0", param_variation="0.0", dynamic_rate="0.0", cct="True", valid="True",
               success_rate="1.0", timeout="False", deadlock="False", makespan=repr(float(makespan)))
    row.update({k: str(v) for k, v in extra.items()})
    return row


def test_gaps_from_a_reference_csv(tmp_path, capsys):
    digest = instance_digest(load_instance(testsets.testset_path("S1", 0)))
    ref = tmp_path / "reference.csv"
    write_results(ref, [_row("cpsat", "S1-000", digest, 16.0, lower_bound=12.5, objective=16.0),
                        _row("ga", "S1-000", digest, 15.0)])
    out = tmp_path / "bench"
    assert bench("--scenarios", "S1", "--planners", "greedy", "--instances", "2", "--jobs", "1",
                 "--out", str(out), "--reference", str(ref), "--quiet") == 0
    rows = {r["instance"]: r for r in rows_of(out / "results.csv")}
    ms = float(rows["S1-000"]["makespan"])
    assert float(rows["S1-000"]["gap_to_best"]) == pytest.approx(ms / 15.0 - 1)  # ga's 15 beats cpsat's 16
    assert float(rows["S1-000"]["gap_to_lb"]) == pytest.approx(ms / 12.5 - 1)
    assert rows["S1-001"]["gap_to_best"] == rows["S1-001"]["gap_to_lb"] == ""  # no CP-SAT run of S1-001
    assert "| gap_to_lb |" in (out / "summary.md").read_text()

    # rules: no gap without CP-SAT, none for failed or perturbed runs, other digests don't count
    rows = [_row("greedy", "S1-000", "d", 20.0), _row("cpsat", "S1-000", "d", 18.0, lower_bound=16.0),
            _row("greedy", "S1-000", "d", 100.0, success_rate=0.9),
            _row("greedy", "S1-000", "d", 30.0, failure_prob=0.3),
            _row("greedy", "S1-001", "d", 20.0), _row("cpsat", "S1-001", "other", 10.0, lower_bound=10.0)]
    gaps = [(r["gap_to_best"], r["gap_to_lb"]) for r in compute_gaps(rows)]
    assert float(gaps[0][0]) == pytest.approx(20 / 18 - 1) and float(gaps[0][1]) == pytest.approx(20 / 16 - 1)
    assert float(gaps[1][0]) == 0.0 and float(gaps[1][1]) == pytest.approx(18 / 16 - 1)
    assert gaps[2] == gaps[3] == gaps[4] == ("", "")


@pytest.mark.parametrize("argv, message", [
    (["--instances", "0"], "--instances = 0"),
    (["--instances", "x"], "--instances"),
    (["--planners", "no_such_planner"], "--planners = 'no_such_planner'"),
    (["--planners", "greedy:no_such_option=1"], "no_such_option = 1: unknown option of planner greedy"),
    (["--planners", "ga:n_gen=1,n_gen=2"], "n_gen = '2': given twice"),
    (["--planners", "ga:n_gen"], "--planners = 'ga:n_gen': n_gen: unknown"),
    (["--planners", "online:greedy"], "online wraps an offline planner"),
    (["--planners", "online:no_such_planner"], "no_such_planner: unknown"),
    (["--planner-opt", "ga.n_gen=1"], "unrecognized arguments"),
    (["--scenarios", "S9"], "--scenarios = 'S9'"),
    (["--failure-prob", "1.5"], "--failure-prob = 1.5"),
    (["--levels", "0.2"], "goes with --robustness"),
    (["--robustness", "--dynamic-rate", "0.1"], "--robustness"),
    (["--seeds", "0"], "--seeds = 0"),
])
def test_bad_options_exit_2_with_one_line(tmp_path, capsys, argv, message):
    out = tmp_path / "never"
    assert bench("--planners", "greedy", "--out", str(out), *argv) == 2
    err = capsys.readouterr().err
    assert err.startswith("hetuav: error: ") and err.count("\n") == 1 and message in err
    assert not out.exists()


def test_robustness_mode_writes_its_tables_and_plots(tmp_path, capsys):
    out = tmp_path / "rob"
    assert bench("--robustness", "--planners", "greedy", "bench_test_first_fit", "--instances", "1",
                 "--levels", "0", "0.5", "--jobs", "1", "--out", str(out), "--quiet") == 0
    rows = rows_of(out / "results.csv")
    assert len(rows) == 2 * 4 and all(r["scenario"] == "S2" and r["valid"] == "True" for r in rows)
    levels = {(r["failure_prob"], r["param_variation"], r["dynamic_rate"]) for r in rows}
    assert levels == {("0.0", "0.0", "0.0"), ("0.5", "0.0", "0.0"), ("0.0", "0.5", "0.0"), ("0.0", "0.0", "0.5")}
    replanned = [r for r in rows if r["planner"] == "bench_test_first_fit" and r["dynamic_rate"] == "0.5"]
    assert int(replanned[0]["replans"]) >= 1
    text = (out / "robustness.md").read_text()
    for factor in ("failure_prob", "param_variation", "dynamic_rate"):
        assert f"## {factor}" in text and (out / f"robustness_{factor}.png").stat().st_size > 0


# ---- re-planning ------------------------------------------------------------------------------
def test_replanning_follower_replans_on_a_failure_and_the_schedule_validates():
    inst = load_instance(testsets.testset_path("S1", 0))
    # without re-planning, uav_0 failing at t = 1 leaves its partners waiting for ever
    sim = Simulator(inst, SimConfig(cct=False, plan_mode=True), failures={0: 1.0})
    follower = PlanFollower(FirstFit().plan(inst, 0))
    while not sim.done:
        sim.act(follower.decide(sim.view()))
    assert sim.deadlock

    planner = FirstFit()
    s = run_episode_replanning(inst, planner, seed=0, failures={0: 1.0})
    assert validate_schedule(inst, s) == []
    assert len(planner.starts) == 2 and planner.starts[0] is None  # the nominal plan, then one re-plan
    start = planner.starts[1]
    assert start.t == pytest.approx(1.0) and not start.alive[0] and start.alive[1:].all()
    assert (start.uav_ready >= 1.0).all() and start.task_open.all()  # nothing done by t = 1
    assert s.planner["info"]["replans"] == 1 and s.planner["info"]["lower_bound"] == 1.0
    assert s.planner["info"]["replan_events"][0]["failed"] == [0]
    assert s.metrics["success_rate"] == 1.0 and not s.outcome["deadlock"]
    assert s.uavs[0].segments[-1].kind == "failed"


def test_replanning_follower_plans_only_visible_tasks_and_replans_when_one_appears():
    inst = load_instance(testsets.testset_path("S1", 1))
    planner = FirstFit()
    s = run_episode_replanning(inst, planner, seed=3, perturbation=Perturbation(dynamic_rate=0.2))
    assert validate_schedule(inst, s) == []
    hidden = sum(1 for t in s.tasks if t.appear > 0)
    assert hidden == 4 and s.planner["info"]["replans"] == hidden
    assert planner.starts[0] is not None and planner.starts[0].task_open.sum() == inst.p - hidden
    assert s.metrics["success_rate"] == 1.0


def test_replanning_is_the_plain_run_without_perturbation():
    from hetuav_ros.planners.episode import run_episode

    inst = load_instance(testsets.testset_path("S1", 2))
    a = run_episode_replanning(inst, FirstFit(), seed=1)
    b = run_episode(inst, FirstFit(), seed=1)
    assert a.metrics == b.metrics and a.planner["info"]["replans"] == 0
    with pytest.raises(TypeError):
        ReplanningFollower(Boom())


@register("bench_test_exit")
class DiesHard(OnlinePlanner):
    """Kills its worker process, as the out-of-memory killer would."""

    name = "bench_test_exit"

    def decide(self, view):
        import os
        os._exit(3)


def test_a_worker_that_dies_is_an_error_row_and_the_others_still_run(tmp_path):
    path = str(testsets.testset_path("S1", 0))
    specs = [RunSpec("S1", 0, name, 0, instance_path=path, out_dir=str(tmp_path))
             for name in ("bench_test_exit", "greedy", "random")]
    run_sweep(specs, tmp_path, jobs=2, progress=False, say=lambda line: None)
    by = {r["planner"]: r for r in read_results(tmp_path / "results.csv")}
    assert len(by) == 3 and "worker process died" in by["bench_test_exit"]["error"]
    assert by["greedy"]["valid"] == by["random"]["valid"] == "True"


def test_results_csv_has_no_blank_lines_after_a_resume(tmp_path):
    path = str(testsets.testset_path("S1", 0))
    for names in (["greedy"], ["greedy", "random"]):
        specs = [RunSpec("S1", 0, n, 0, instance_path=path, out_dir=str(tmp_path)) for n in names]
        run_sweep(specs, tmp_path, jobs=1, progress=False)
        write_results(tmp_path / "results.csv", read_results(tmp_path / "results.csv"))
    lines = (tmp_path / "results.csv").read_text().split("\n")
    assert len(lines) == 4 and lines[-1] == "" and all(lines[:-1])


def test_planner_specs_fill_the_planner_column_and_resume(tmp_path, capsys):
    out = tmp_path / "specs"
    argv = ("--scenarios", "S1", "--planners", "greedy:join_first=false", "greedy", "online:dispatch",
            "--instances", "1", "--jobs", "1", "--out", str(out), "--quiet")
    assert bench(*argv) == 0
    rows = read_results(out / "results.csv")
    assert sorted(r["planner"] for r in rows) == ["greedy", "greedy:join_first=false", "online:dispatch"]
    assert "planner_options" not in rows[0]
    assert (out / "gantt_S1_greedy-join_first=false.png").is_file() and (out / "gantt_S1_online-dispatch.png").is_file()
    capsys.readouterr()
    assert bench(*argv) == 0
    assert "0 run now, 3 already in results.csv" in capsys.readouterr().out


def test_results_with_an_options_column_read_as_specs():
    """Files written when the options had a column of their own (planner_options JSON)."""
    from pathlib import Path
    path = Path(__file__).resolve().parents[1] / "docs" / "results" / "bench-full" / "results.csv"
    rows = read_results(path)
    planners = {r["planner"] for r in rows}
    assert {"ga:n_gen=50", "pso:n_gen=100", "cpsat:time_limit=15", "greedy"} <= planners
    assert any(r["gap_to_best"] for r in compute_gaps(rows))  # cpsat:time_limit=15 is the exact planner


def test_the_decision_cost_charges_a_planners_start_once_and_per_uav():
    """``bench_lookahead.py cost``: base=plan's GA runs at the mission's start (``reset``, ``prepare``), not
    in a decision; the table charges it to the decisions once per mission and once per UAV."""
    from hetuav_ros.bench.lookahead import cost_table, run_specs

    greedy, plan = run_specs("S1", [0], ["greedy", "lookahead:base=plan,plan_gens=2,budget=2"])
    g, p = greedy.row(), plan.row()
    assert g["start_cpu_s_mean"] < 0.05 < p["start_cpu_s_mean"]
    n = plan.uavs[0]
    assert p["cpu_ms_mean_start_once"] == pytest.approx(p["cpu_ms_mean"] + 1e3 * plan.start_cpu[0] / p["decisions"])
    assert p["cpu_ms_mean_start_per_uav"] == pytest.approx(
        p["cpu_ms_mean"] + 1e3 * n * plan.start_cpu[0] / p["decisions"])
    table = cost_table([g, p])
    assert table.count("\n") == 3 and "start CPU per mission" in table


def test_budget_runs_replot_together_with_the_default_marked(tmp_path):
    """``bench_lookahead.py replot``: the budget rows of several runs (scenarios run side by
    side) make one plot; the reference's rows (no ``budget=``) are left out."""
    import json
    import subprocess
    import sys

    from hetuav_ros.bench.lookahead import budget_means

    a = [{"scenario": "S1", "spec": "policy", "makespan": 30.0},
         {"scenario": "S1", "spec": "lookahead:plan_cache=/x,budget=1", "makespan": 20.0},
         {"scenario": "S1", "spec": "lookahead:plan_cache=/x,budget=8", "makespan": 18.0}]
    b = [{"scenario": "S4", "spec": "policy", "makespan": 25.0},
         {"scenario": "S4", "spec": "lookahead:budget=4", "makespan": 15.5}]
    assert budget_means(a + b) == {"S1": {1: 20.0, 8: 18.0}, "S4": {4: 15.5}}
    for name, rows in (("a", a), ("b", b)):
        (tmp_path / name).mkdir()
        (tmp_path / name / "results.json").write_text(json.dumps(rows))
    script = Path(__file__).resolve().parents[1] / "scripts" / "bench_lookahead.py"
    r = subprocess.run([sys.executable, str(script), "replot", "--results", str(tmp_path / "a"),
                        str(tmp_path / "b"), "--out", str(tmp_path / "all")], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
    assert (tmp_path / "all" / "budget.png").stat().st_size > 1000
    assert json.loads((tmp_path / "all" / "results.json").read_text()) == a + b
