"""The ``hetuav`` command line: round trips, summaries, and one clear line for every bad input."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

from hetuav_ros import cli
from hetuav_ros.cli import main
from hetuav_ros.core.instance_io import load_instance
from hetuav_ros.core.metrics import METRIC_KEYS
from hetuav_ros.core.schedule import load_schedule

REPO = Path(__file__).resolve().parents[1]
PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


pytestmark = pytest.mark.usefixtures("plain_tables")  # conftest.py; instance_file too


@pytest.fixture
def schedule_file(tmp_path, instance_file) -> Path:
    path = tmp_path / "schedule.json"
    assert main(["simulate", str(instance_file), "--planner", "greedy", "-o", str(path)]) == 0
    return path


def usage_error(capsys, argv: list[str]) -> str:
    """Run ``argv``; it must exit 2 with exactly one ``hetuav: error:`` line. Returns that line."""
    capsys.readouterr()
    assert main(argv) == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("hetuav: error: "), err
    assert "Traceback" not in err
    return lines[0]


def files_in(path: Path) -> list[str]:
    return sorted(p.name for p in path.iterdir())


# ---- round trip ---------------------------------------------------------------------------
def test_gen_simulate_validate_round_trip(tmp_path, capsys):
    inst = tmp_path / "inst.json"
    sched = tmp_path / "out" / "schedule.json"
    png = tmp_path / "out" / "gantt.png"
    assert main(["gen", "--scenario", "S1", "--seed", "7", "-o", str(inst)]) == 0
    loaded = load_instance(inst)
    assert (loaded.n, loaded.m, loaded.p, loaded.d, loaded.name) == (9, 3, 20, 3, "S1-seed7")

    capsys.readouterr()
    assert main(["simulate", str(inst), "--planner", "greedy", "--seed", "3", "-o", str(sched),
                 "--gantt", str(png)]) == 0
    out = capsys.readouterr().out
    assert "makespan" in out and "success_rate" in out
    assert f"wrote {sched}" in out and f"wrote {png}" in out
    assert png.read_bytes()[:8] == PNG_MAGIC
    schedule = load_schedule(sched)
    assert schedule.planner["name"] == "greedy" and schedule.planner["seed"] == 3
    assert files_in(sched.parent) == ["gantt.png", "schedule.json"]  # no temporary files left

    assert main(["validate", str(inst), str(sched)]) == 0
    assert capsys.readouterr().out.startswith("OK")


def test_simulate_scenario_json_metrics(tmp_path, capsys):
    assert main(["simulate", "--scenario", "S2", "--seed", "0", "--planner", "random", "--json"]) == 0
    metrics = json.loads(capsys.readouterr().out)
    assert list(metrics) == list(METRIC_KEYS)
    assert 0.0 <= metrics["success_rate"] <= 1.0


def test_simulate_perturbed_without_cct(tmp_path, capsys, instance_file):
    sched = tmp_path / "s.json"
    assert main(["simulate", str(instance_file), "--no-cct", "--failure-prob", "0.3", "--param-variation", "0.2",
                 "--dynamic-rate", "0.25", "--seed", "5", "-o", str(sched), "--json"]) == 0
    schedule = load_schedule(sched)
    assert schedule.sim["cct"] is False
    assert schedule.perturbation["failure_prob"] == 0.3
    assert schedule.perturbation["param_variation"] == 0.2
    assert schedule.perturbation["dynamic_rate"] == 0.25
    assert main(["validate", str(instance_file), str(sched)]) == 0


def test_gen_sizes_and_count(tmp_path, capsys):
    one = tmp_path / "one.json"
    assert main(["gen", "--n", "6", "--m", "2", "--p", "5", "--d", "3", "--r-max", "2", "--dim", "3",
                 "--speed", "0.3", "--seed", "1", "-o", str(one)]) == 0
    inst = load_instance(one)
    assert (inst.n, inst.m, inst.p, inst.d, inst.dim) == (6, 2, 5, 3, 3)
    assert all(t.speed == 0.3 for t in inst.uav_types)

    folder = tmp_path / "many"
    assert main(["gen", "--scenario", "S2", "--seed", "10", "--count", "3", "-o", str(folder)]) == 0
    assert files_in(folder) == ["S2-seed10.json", "S2-seed11.json", "S2-seed12.json"]
    assert [load_instance(folder / f).meta["seed"] for f in files_in(folder)] == [10, 11, 12]
    # Same seed, same instance: the generator is deterministic through the CLI too.
    again = tmp_path / "again.json"
    assert main(["gen", "--scenario", "S2", "--seed", "11", "-o", str(again)]) == 0
    assert again.read_text() == (folder / "S2-seed11.json").read_text()


def test_show_instance_and_schedule(tmp_path, capsys, instance_file, schedule_file):
    capsys.readouterr()
    assert main(["show", str(instance_file)]) == 0
    out = capsys.readouterr().out
    assert "n=9 UAVs" in out and "p=20 tasks" in out
    assert "uav_0..uav_2" in out  # types list their UAVs
    assert "requirement" in out

    png = tmp_path / "show.png"
    assert main(["show", str(instance_file), str(schedule_file), "--segments", "--gantt", str(png)]) == 0
    out = capsys.readouterr().out
    assert "per-UAV timeline" in out and "uav_8" in out
    assert "makespan" in out
    assert "validation: OK" in out
    assert "fly to task" in out  # --segments
    assert png.read_bytes()[:8] == PNG_MAGIC


def test_planners_lists_names(capsys):
    assert main(["planners"]) == 0
    names = capsys.readouterr().out.split()
    assert "greedy" in names and "random" in names


def test_rich_tables_when_installed(monkeypatch, capsys, instance_file):
    pytest.importorskip("rich")
    monkeypatch.setattr(cli.output, "USE_RICH", True)
    monkeypatch.setattr(sys.stdout, "isatty", lambda: True, raising=False)
    assert main(["show", str(instance_file)]) == 0
    assert "(0." in capsys.readouterr().out  # positions survive (no markup eaten)


# ---- validate catches tampering ---------------------------------------------------------------
def test_validate_catches_tampered_metric(tmp_path, capsys, instance_file, schedule_file):
    doc = json.loads(schedule_file.read_text())
    doc["metrics"]["makespan"] += 1.0
    tampered = tmp_path / "tampered.json"
    tampered.write_text(json.dumps(doc))
    capsys.readouterr()
    assert main(["validate", str(instance_file), str(tampered)]) == 1
    out = capsys.readouterr().out
    assert out.startswith("INVALID")
    assert "metrics.makespan" in out


def test_validate_against_another_instance(tmp_path, capsys, schedule_file):
    other = tmp_path / "other.json"
    assert main(["gen", "--scenario", "S1", "--seed", "8", "-o", str(other)]) == 0
    assert main(["validate", str(other), str(schedule_file)]) == 1


# ---- bad input: one line, exit 2 ----------------------------------------------------------------
def test_bad_instance_file(tmp_path, capsys):
    bad = tmp_path / "bad.json"
    doc = {"format": "hetuav.instance", "version": 1,
           "uav_types": [{"skills": [1, 0], "base": [0.1, 0.2], "count": 1}],
           "tasks": [{"position": [0.5, 0.5], "requirement": [1, 0], "duration": -2.0}]}
    bad.write_text(json.dumps(doc))
    for argv in (["simulate", str(bad)], ["show", str(bad)], ["validate", str(bad), str(bad)]):
        line = usage_error(capsys, argv)
        assert "bad.json" in line and "tasks[0].duration" in line and "-2.0" in line

    broken = tmp_path / "broken.json"
    broken.write_text('{"format": "hetuav.instance", ')
    line = usage_error(capsys, ["show", str(broken)])
    assert "broken.json" in line and "not JSON" in line


def test_missing_files(tmp_path, capsys, instance_file):
    missing = tmp_path / "nope.json"
    line = usage_error(capsys, ["simulate", str(missing)])
    assert "nope.json" in line and "cannot read" in line
    line = usage_error(capsys, ["validate", str(instance_file), str(missing)])
    assert "nope.json" in line


def test_schedule_file_given_as_instance(capsys, instance_file, schedule_file):
    line = usage_error(capsys, ["validate", str(schedule_file), str(instance_file)])
    assert "format" in line and "hetuav.schedule" in line


@pytest.mark.parametrize("option, value", [
    ("--failure-prob", "1.5"),
    ("--param-variation", "-0.1"),
    ("--dynamic-rate", "nan"),
])
def test_out_of_range_perturbation(tmp_path, capsys, instance_file, option, value):
    sched = tmp_path / "s.json"
    line = usage_error(capsys, ["simulate", str(instance_file), option, value, "-o", str(sched)])
    assert option in line and value in line and "[0, 1]" in line
    assert not sched.exists()


def test_unknown_planner(capsys, instance_file):
    line = usage_error(capsys, ["simulate", str(instance_file), "--planner", "telepathy"])
    assert "planner" in line and "telepathy" in line and "greedy" in line


def test_unknown_planner_option(capsys, instance_file):
    line = usage_error(capsys, ["simulate", str(instance_file), "--planner", "greedy:strategy=x"])
    assert line.startswith("hetuav: error: strategy = 'x': unknown option of planner greedy")


@pytest.mark.parametrize("spec, key", [
    ("greedy:join_first=", "join_first"),       # no value
    ("ga:n_gen=1,n_gen=2", "n_gen"),            # twice
    ("ga:weights=[1,2", "weights"),             # unbalanced bracket
    ("ga:=3", "planner"),                       # no key
    ("", "planner"),                            # no name
    ("--strategy", "planner"),                  # not a name (argparse passes it as the value)
])
def test_bad_planner_spec_is_one_line_naming_the_key(capsys, instance_file, spec, key):
    line = usage_error(capsys, ["simulate", str(instance_file), f"--planner={spec}"])
    assert line.startswith(f"hetuav: error: {key} = ")


def test_unknown_scenario(tmp_path, capsys):
    for argv in (["gen", "--scenario", "S9", "-o", str(tmp_path / "a.json")], ["simulate", "--scenario", "S9"]):
        line = usage_error(capsys, argv)
        assert "scenario" in line and "S9" in line and "S1" in line
    assert files_in(tmp_path) == []


def test_bad_generator_values(tmp_path, capsys):
    line = usage_error(capsys, ["gen", "--n", "10", "--m", "3", "--p", "4", "--d", "3", "-o", str(tmp_path / "a.json")])
    assert "n = 10" in line
    line = usage_error(capsys, ["gen", "--n", "9", "-o", str(tmp_path / "a.json")])
    assert "--m" in line
    line = usage_error(capsys, ["gen", "--scenario", "S1", "--dim", "4", "-o", str(tmp_path / "a.json")])
    assert "dim = 4" in line
    line = usage_error(capsys, ["gen", "--scenario", "S1", "--seed", "3", "--count", "0", "-o", str(tmp_path / "d")])
    assert "--count = 0" in line
    line = usage_error(capsys, ["gen", "--scenario", "S1", "--fleet", "foo", "-o", str(tmp_path / "a.json")])
    assert line == "hetuav: error: --fleet = 'foo': unknown fleet family; known: paper, specialists, mixed"
    line = usage_error(capsys, ["gen", "--n", "6", "--m", "2", "--p", "4", "--d", "3", "--fleet", "specialists",
                                "-o", str(tmp_path / "a.json")])
    assert "m = 2" in line and "specialists" in line
    assert files_in(tmp_path) == []


def test_gen_fleet_families(tmp_path, capsys):
    """--fleet reaches the generator; --scenario SP is the SP test set's generator (specialists)."""
    from hetuav_ros.core.instance_io import load_instance

    out = tmp_path / "sp.json"
    assert main(["gen", "--scenario", "SP", "--seed", "5000007", "-o", str(out)]) == 0
    committed = load_instance(Path(__file__).resolve().parents[1] / "data" / "testsets" / "SP" / "SP-007.json")
    got = load_instance(out)
    assert (got.uav_types, got.tasks, got.meta["params"]) == (committed.uav_types, committed.tasks,
                                                                committed.meta["params"])
    assert main(["gen", "--scenario", "S2", "--fleet", "specialists", "--seed", "3", "-o", str(out)]) == 0
    assert [sum(t.skills) for t in load_instance(out).uav_types] == [1] * 5
    assert main(["gen", "--n", "8", "--m", "4", "--p", "6", "--d", "4", "--fleet", "mixed", "-o", str(out)]) == 0
    assert [sum(t.skills) >= 2 for t in load_instance(out).uav_types] == [False, False, True, True]


def test_conflicting_or_missing_instance(capsys, instance_file):
    usage_error(capsys, ["simulate"])
    usage_error(capsys, ["simulate", str(instance_file), "--scenario", "S1"])
    line = usage_error(capsys, ["simulate", str(instance_file), "--seed", "-1"])
    assert "--seed = -1" in line
    line = usage_error(capsys, ["show", str(instance_file), "--gantt", "x.png"])
    assert "SCHEDULE" in line


def test_argparse_errors_are_one_line(capsys, instance_file):
    line = usage_error(capsys, ["simulate", str(instance_file), "--frobnicate"])
    assert "--frobnicate" in line and "hetuav simulate --help" in line
    line = usage_error(capsys, ["simulate", str(instance_file), "--failure-prob", "lots"])
    assert "lots" in line
    usage_error(capsys, ["teleport"])
    usage_error(capsys, [])


def test_nothing_written_on_failure(tmp_path, capsys, instance_file):
    out = tmp_path / "out"
    usage_error(capsys, ["simulate", str(instance_file), "--planner", "nope", "-o", str(out / "s.json"),
                         "--gantt", str(out / "g.png")])
    assert not out.exists()
    # An output that cannot be written: the schedule must not be left behind either.
    (tmp_path / "blocker").write_text("a file, not a directory")
    sched = out / "s.json"
    line = usage_error(capsys, ["simulate", str(instance_file), "-o", str(sched),
                                "--gantt", str(tmp_path / "blocker" / "g.png")])
    assert "blocker" in line
    assert not sched.exists()


def test_help_of_every_command(capsys):
    for command in ("gen", "simulate", "validate", "show", "planners"):
        assert main([command, "--help"]) == 0
        out = capsys.readouterr().out
        assert "example" in out, command
    assert main(["--help"]) == 0
    assert "simulate" in capsys.readouterr().out


# ---- as a program -------------------------------------------------------------------------
def test_module_help_in_a_subprocess(tmp_path):
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(filter(None, [str(REPO), os.environ.get("PYTHONPATH")]))}
    res = subprocess.run([sys.executable, "-m", "hetuav_ros.cli", "--help"], capture_output=True, text=True,
                         env=env, cwd=tmp_path, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "usage: hetuav" in res.stdout and "simulate" in res.stdout
    res = subprocess.run([sys.executable, "-m", "hetuav_ros", "planners"], capture_output=True, text=True,
                         env=env, cwd=tmp_path, timeout=120)
    assert res.returncode == 0, res.stderr
    assert "greedy" in res.stdout.split()


def test_simulate_reports_an_invalid_schedule_and_writes_nothing(tmp_path, capsys, monkeypatch, instance_file):
    import hetuav_ros.core.validate as validate

    monkeypatch.setattr(validate, "validate_schedule", lambda inst, sched: ["uav_0: made-up problem"])
    out = tmp_path / "out"
    capsys.readouterr()
    assert main(["simulate", str(instance_file), "-o", str(out / "s.json"), "--gantt", str(out / "g.png")]) == 1
    err = capsys.readouterr().err
    assert "invalid schedule" in err and "uav_0: made-up problem" in err
    assert not out.exists()


def test_planner_options_reach_the_planner_and_bad_ones_are_one_line(capsys):
    from hetuav_ros.cli import main as cli_main
    assert cli_main(["simulate", "--scenario", "S1", "--planner", "greedy:join_first=false", "--json"]) == 0
    assert cli_main(["simulate", "--scenario", "S1", "--planner", "greedy:nosuch=1"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "nosuch" in err[0]
    assert cli_main(["simulate", "--scenario", "S1", "--planner", "greedy:novalue"]) == 2
    for gone in (["--planner-opt", "join_first=false"], ["--strategy", "sample"]):  # the old forms are gone
        assert cli_main(["simulate", "--scenario", "S1", *gone]) == 2
        assert "unrecognized arguments" in capsys.readouterr().err


def test_train_hands_its_options_to_the_trainer(capsys):
    import importlib.util

    import pytest as _pytest
    if importlib.util.find_spec("torch") is None:
        _pytest.skip("torch is not installed: bash scripts/setup_env.sh policy")
    from hetuav_ros.cli import main as cli_main
    assert cli_main(["train", "--help"]) == 0
    assert "--total-steps" in capsys.readouterr().out
    assert cli_main(["train", "--bogus"]) == 2
