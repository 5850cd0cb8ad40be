"""Hostile files: every reader goes through the bounded reader (hetuav_ros/core/files.py).

A FIFO never hangs a command, a device never grows without limit, an oversized file and
JSON nested 10^5 deep are refused with one line naming the file and the reason (exit 2).
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import threading
from pathlib import Path

import pytest

from hetuav_ros.cli import main
from hetuav_ros.core import files
from hetuav_ros.core.errors import InputError

LAUNCH = Path(__file__).resolve().parents[1] / "scripts" / "launch_swarm.py"


pytestmark = pytest.mark.usefixtures("plain_tables")  # conftest.py; instance_file too


@pytest.fixture
def fifo(tmp_path):
    path = tmp_path / "pipe.json"
    os.mkfifo(path)
    yield path
    try:  # release a reader that blocked on it (the old code): open a writer without blocking
        os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
    except OSError:
        pass


def within(seconds: float, fn, *args):
    """``fn(*args)`` in a thread; fails the test (not hangs it) if it takes longer."""
    out: dict = {}

    def go():
        try:
            out["value"] = fn(*args)
        except BaseException as e:  # noqa: BLE001
            out["error"] = e

    t = threading.Thread(target=go, daemon=True)
    t.start()
    t.join(seconds)
    assert not t.is_alive(), f"{getattr(fn, '__name__', fn)} still running after {seconds} s"
    if "error" in out:
        raise out["error"]
    return out["value"]


def one_line_exit_2(capsys, argv) -> str:
    capsys.readouterr()
    assert within(30, main, argv) == 2
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1 and lines[0].startswith("hetuav: error: ") and "Traceback" not in err, err
    return lines[0]


def test_a_fifo_as_instance_or_schedule_is_refused_at_once(capsys, fifo, instance_file):
    line = one_line_exit_2(capsys, ["simulate", str(fifo)])
    assert str(fifo) in line and "FIFO" in line and "not a regular file" in line
    line = one_line_exit_2(capsys, ["validate", str(instance_file), str(fifo)])
    assert str(fifo) in line and "FIFO" in line


def test_a_device_as_instance_is_refused_without_reading_it(capsys):
    line = one_line_exit_2(capsys, ["show", "/dev/zero"])
    assert "/dev/zero" in line and "character device" in line


def test_a_folder_as_instance_is_refused(capsys, tmp_path):
    line = one_line_exit_2(capsys, ["simulate", str(tmp_path)])
    assert str(tmp_path) in line and "folder" in line


def test_an_oversized_instance_is_refused_before_it_is_read(capsys, tmp_path):
    big = tmp_path / "big.json"
    with open(big, "wb") as f:
        f.truncate(files.MAX_BYTES["instance"] + 1)  # sparse: costs no disk
    line = one_line_exit_2(capsys, ["simulate", str(big)])
    assert "big.json" in line and "larger than the 64 MiB" in line


@pytest.mark.parametrize("depth", [500, 100_000])
def test_deeply_nested_json_is_one_line(capsys, tmp_path, instance_file, depth):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * depth + "]" * depth)
    line = one_line_exit_2(capsys, ["simulate", str(deep)])
    assert "deep.json" in line and f"nested deeper than {files.MAX_JSON_DEPTH}" in line
    line = one_line_exit_2(capsys, ["validate", str(instance_file), str(deep)])
    assert "deep.json" in line and "nested deeper" in line


def test_launch_swarm_refuses_a_deeply_nested_instance_with_one_line(tmp_path):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 100_000)
    r = subprocess.run([sys.executable, str(LAUNCH), str(deep), "-o", str(tmp_path / "run")],
                       capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and "deep.json" in lines[0] and "nested deeper" in lines[0], r.stderr
    assert not (tmp_path / "run").exists()


def test_a_symlink_to_an_instance_is_followed(capsys, tmp_path, instance_file):
    link = tmp_path / "link.json"
    link.symlink_to(instance_file)
    assert main(["show", str(link)]) == 0


def test_policy_and_params_files_go_through_the_reader(fifo):
    from hetuav_ros.policy.checkpoint import load_checkpoint
    from hetuav_ros.ros.zenoh_nodes import _read_params_file

    with pytest.raises(InputError, match="FIFO"):
        within(10, load_checkpoint, fifo)
    with pytest.raises(InputError, match="character device"):
        within(10, load_checkpoint, "/dev/zero")
    with pytest.raises(InputError, match="FIFO"):
        within(10, _read_params_file, str(fifo))


def test_a_results_csv_that_is_a_fifo_is_refused(fifo):
    from hetuav_ros.bench.results import read_results

    with pytest.raises(InputError, match="FIFO"):
        within(10, read_results, fifo)


def test_the_reader_reads_at_most_the_cap(tmp_path, monkeypatch):
    p = tmp_path / "x.json"
    p.write_text("[1, 2, 3]")
    assert files.read_json(p, "instance") == [1, 2, 3]
    monkeypatch.setitem(files.MAX_BYTES, "instance", 4)
    with pytest.raises(InputError, match="larger than"):
        files.read_json(p, "instance")
    assert files.json_depth([[1], {"a": [[]]}]) == 4 and files.json_depth(3) == 0


# ---- physical sanity limits, checked when the instance is loaded ---------------------------
def _doc(**change):
    doc = {"format": "hetuav.instance", "version": 1,
           "uav_types": [{"skills": [1, 0], "base": [0.1, 0.2], "count": 2},
                         {"skills": [0, 1], "base": [0.1, 0.2], "count": 2}],
           "tasks": [{"position": [0.5, 0.5], "requirement": [1, 1], "duration": 2.0}]}
    for path, value in change.items():
        where, key = path.rsplit("__", 1) if "__" in path else ("", path)
        obj = doc
        for part in where.split("__") if where else []:
            obj = obj[part] if not part.isdigit() else obj[int(part)]
        obj[key] = value
    return doc


@pytest.mark.parametrize("change,field,shown", [
    ({"uav_types__0__count": 10 ** 9}, "uav_types[0].count", "at most 10000"),
    ({"uav_types__0__speed": 1e308}, "uav_types[0].speed", "speed must be in [0.0001, 10000]"),
    ({"uav_types__0__speed": 1e-300}, "uav_types[0].speed", "speed must be in [0.0001, 10000]"),
    ({"tasks__0__duration": 1e300}, "tasks[0].duration", "duration must be in [1e-06, 1e+06]"),
    ({"tasks__0__duration": 1e-300}, "tasks[0].duration", "duration must be in"),
    ({"t_limit": 1e300}, "t_limit", "at most 1e+07"),
    ({"name": "x" * 700_000}, "name", "700000 characters: at most 256"),
])
def test_values_the_simulator_cannot_run_are_refused_at_load(capsys, tmp_path, change, field, shown):
    import jsonschema

    doc = _doc(**change)
    path = tmp_path / "inst.json"
    path.write_text(json.dumps(doc))
    line = one_line_exit_2(capsys, ["simulate", str(path)])
    assert "inst.json" in line and f"{field} = " in line and shown in line, line
    assert len(line) < 400
    schema = json.loads((Path(__file__).resolve().parents[1] / "msg_schemas" / "instance.schema.json").read_text())
    with pytest.raises(jsonschema.ValidationError):  # the schema states the same limits
        jsonschema.validate(doc, schema)
    jsonschema.validate(_doc(), schema)


def test_control_characters_in_names_are_escaped_when_printed(capsys, tmp_path):
    path = tmp_path / "inst.json"
    path.write_text(json.dumps(_doc(name="a\x1b[31mred\x07\nline")))
    capsys.readouterr()
    assert main(["show", str(path)]) == 0
    out = capsys.readouterr().out
    assert "\x1b" not in out and "\x07" not in out
    assert "a\\x1b[31mred\\x07\\nline" in out
    sched = tmp_path / "s.json"
    assert main(["simulate", str(path), "-o", str(sched)]) == 0
    capsys.readouterr()
    assert main(["show", str(path), str(sched)]) == 0
    assert "\x1b" not in capsys.readouterr().out


# ---- outputs ----------------------------------------------------------------------------
@pytest.mark.parametrize("option", ["-o", "--gantt"])
def test_an_output_that_is_the_commands_input_is_refused(capsys, tmp_path, instance_file, option):
    before = instance_file.read_bytes()
    line = one_line_exit_2(capsys, ["simulate", str(instance_file), option, str(instance_file)])
    assert option in line and "inst.json" in line and "input" in line
    link = tmp_path / "alias.json"
    link.symlink_to(instance_file)
    line = one_line_exit_2(capsys, ["simulate", str(instance_file), option, str(link)])
    assert "input" in line
    assert instance_file.read_bytes() == before


def test_record_onto_the_input_is_refused(capsys, instance_file):
    before = instance_file.read_bytes()
    line = one_line_exit_2(capsys, ["simulate", str(instance_file), "--record", str(instance_file)])
    assert ("--record" in line and "input" in line) or "rerun-sdk" in line
    assert instance_file.read_bytes() == before


def test_an_output_onto_a_fifo_or_a_device_is_refused(capsys, fifo, instance_file):
    line = one_line_exit_2(capsys, ["simulate", str(instance_file), "-o", str(fifo)])
    assert "-o" in line and "FIFO" in line
    assert fifo.is_fifo()
    line = one_line_exit_2(capsys, ["simulate", str(instance_file), "-o", "/dev/null"])
    assert "/dev/null" in line and "character device" in line


def test_atomic_writes_keep_the_mode_follow_symlinks_and_refuse_special_files(tmp_path, fifo):
    from hetuav_ros.core.atomic import write_text_atomic

    p = tmp_path / "secret.json"
    p.write_text("old")
    p.chmod(0o600)
    write_text_atomic(p, "new")
    assert p.read_text() == "new" and (p.stat().st_mode & 0o777) == 0o600
    link = tmp_path / "link.json"
    link.symlink_to(p)
    write_text_atomic(link, "via link")  # followed: the target is replaced, the link stays
    assert link.is_symlink() and p.read_text() == "via link" and (p.stat().st_mode & 0o777) == 0o600
    with pytest.raises(InputError, match="FIFO"):
        write_text_atomic(fifo, "x")
    assert fifo.is_fifo()
    assert sorted(x.name for x in tmp_path.iterdir()) == ["link.json", "pipe.json", "secret.json"]


def test_output_folders_keep_working(tmp_path, capsys):
    out = tmp_path / "instances"
    assert main(["gen", "--scenario", "S2", "--seed", "1", "--count", "2", "-o", str(out)]) == 0
    assert len(list(out.iterdir())) == 2
    assert main(["gen", "--scenario", "S2", "--seed", "1", "--count", "2", "-o", str(out)]) == 0


# ---- every other reader: plan cache, learning-curve CSV, launcher, scripts -------------------
def _teacher(cache_dir):
    from hetuav_ros.planners.follow import PlanTeacher
    from hetuav_ros.planners.simple import GreedyPlanner

    class Fixed:  # an offline planner that counts its calls
        kind, name, calls = "offline", "fixed", 0

        def settings(self):
            return {}

        def plan(self, instance, seed):
            from hetuav_ros.planners.base import Plan
            Fixed.calls += 1
            return Plan([[j for j in range(instance.p) if u == 0] for u in range(instance.n)])

    return PlanTeacher(Fixed(), GreedyPlanner(), cache_dir=str(cache_dir)), Fixed


def test_a_stale_or_corrupt_plan_cache_is_planned_again_and_a_fifo_there_does_not_hang(tmp_path, instance_file):
    from hetuav_ros.core.instance_io import load_instance

    inst = load_instance(instance_file)
    cache = tmp_path / "plans"
    teacher, fixed = _teacher(cache)
    teacher.reset(inst, 0)
    (path,) = cache.glob("*.json")  # beside it, its lock file
    assert fixed.calls == 1
    teacher.reset(inst, 0)
    assert fixed.calls == 1  # reused
    for corrupt in ("[1, 2]", "{", "\xff", json.dumps({"key": "stale", "sequences": []}), "[" * 100_000):
        path.write_text(corrupt) if corrupt != "\xff" else path.write_bytes(b"\xff\xfe")
        teacher.reset(inst, 0)
        assert json.loads(path.read_text())["sequences"], corrupt  # planned again, overwritten whole
    assert fixed.calls == 6
    path.unlink()
    os.mkfifo(path)
    try:
        with pytest.raises(InputError, match="FIFO"):  # refused at once, before planning: no hang
            within(10, teacher.reset, inst, 0)
        assert path.is_fifo() and fixed.calls == 6
    finally:
        try:
            os.close(os.open(path, os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            pass


def test_the_learning_curve_reads_its_csv_through_the_reader_and_keeps_the_png_mode(tmp_path, fifo):
    pytest.importorskip("torch")
    pytest.importorskip("matplotlib")
    from hetuav_ros.training.ppo import plot_curve

    png = tmp_path / "learning_curve.png"
    with pytest.raises(InputError, match="FIFO"):
        within(10, plot_curve, fifo, png)
    csv_path = tmp_path / "progress.csv"
    csv_path.write_text("phase,update,charts/episodic_return,charts/makespan_S1\nppo,1,2.0,30\nppo,2,3.0,28\n")
    png.write_bytes(b"old")
    png.chmod(0o600)
    plot_curve(csv_path, png)
    assert png.read_bytes()[:4] == b"\x89PNG" and (png.stat().st_mode & 0o777) == 0o600
    assert sorted(x.name for x in tmp_path.iterdir()) == ["learning_curve.png", "pipe.json", "progress.csv"]


def test_the_trainer_refuses_a_special_file_in_its_run_folder_before_training(tmp_path):
    pytest.importorskip("torch")
    from hetuav_ros.training.ppo import TrainConfig, train

    run = tmp_path / "x"
    run.mkdir()
    os.mkfifo(run / "progress.csv")  # appended to by the log: the old open() blocked for ever
    cfg = TrainConfig(run_dir=str(tmp_path), exp_name="x", scenarios="S1", total_steps=1, progress=False).finish()
    with pytest.raises(InputError, match="FIFO"):
        within(20, train, cfg)
    assert sorted(p.name for p in run.iterdir()) == ["progress.csv"]


def test_the_launcher_reads_the_uavs_stats_and_metrics_through_the_reader(tmp_path):
    from hetuav_ros.ros.launch import Swarm

    swarm = Swarm(tmp_path, tmp_path / "instance.json", 2, run_id="r1", domain_id=150)
    swarm.logs.mkdir(parents=True)
    swarm.stats_path(0).write_text(json.dumps({"run_id": "r1", "uav": 0, "samples_s": {}}))
    os.mkfifo(swarm.stats_path(1))  # a UAV that never wrote: the old read blocked for ever
    try:
        assert sorted(within(10, swarm.read_uav_stats)) == [0]
    finally:
        try:
            os.close(os.open(swarm.stats_path(1), os.O_WRONLY | os.O_NONBLOCK))
        except OSError:
            pass


def _load_script(name):
    import importlib.util

    spec = importlib.util.spec_from_file_location(name, LAUNCH.parent / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_scripts_read_their_files_through_the_reader(tmp_path, fifo):
    r = subprocess.run([sys.executable, str(LAUNCH.parent / "compare_transport_runs.py"),
                        "--new", str(fifo), "--old", str(fifo)], capture_output=True, text=True, timeout=30)
    assert r.returncode != 0 and "FIFO" in r.stderr and "Traceback" not in r.stderr, r.stderr
    with pytest.raises(InputError, match="FIFO"):  # its baseline cache
        within(10, _load_script("bench_cpsat").run_baselines, [], fifo)


def test_make_testsets_check_reads_through_the_reader(tmp_path, monkeypatch):
    from hetuav_ros.core import testsets
    from hetuav_ros.core.instance_io import instance_to_json

    mod = _load_script("make_testsets")
    path = testsets.testset_path("S1", 0, tmp_path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(instance_to_json(testsets.make_testset_instance("S1", 0)) + "\n")
    assert mod._read(path) == path.read_text()
    monkeypatch.setitem(files.MAX_BYTES, "instance", 16)  # the reader's cap applies: over it, "differs"
    assert mod._read(path) is None
    os.mkfifo(tmp_path / "S1" / "x.json")
    assert within(10, mod._read, tmp_path / "S1" / "x.json") is None


def test_gen_checks_every_output_before_writing_any(capsys, tmp_path, fifo):
    line = one_line_exit_2(capsys, ["gen", "--scenario", "S1", "-o", str(fifo)])
    assert line.startswith("hetuav: error: -o = ") and "FIFO" in line
    out = tmp_path / "many"
    out.mkdir()
    os.mkfifo(out / "S2-seed1.json")
    line = one_line_exit_2(capsys, ["gen", "--scenario", "S2", "--count", "2", "-o", str(out)])
    assert line.startswith("hetuav: error: -o = ") and "FIFO" in line
    assert sorted(p.name for p in out.iterdir()) == ["S2-seed1.json"]  # nothing written


def test_gantt_keeps_the_mode_of_the_chart_it_replaces(capsys, tmp_path, instance_file):
    pytest.importorskip("matplotlib")
    png = tmp_path / "g.png"
    png.write_bytes(b"old")
    png.chmod(0o600)
    link = tmp_path / "link.png"
    link.symlink_to(png)
    assert main(["simulate", str(instance_file), "--gantt", str(link)]) == 0
    assert link.is_symlink() and png.read_bytes()[:4] == b"\x89PNG" and (png.stat().st_mode & 0o777) == 0o600
    assert sorted(p.name for p in tmp_path.iterdir()) == ["g.png", "inst.json", "link.png"]


def test_bench_checks_its_output_files_before_any_run(capsys, tmp_path):
    out = tmp_path / "bench"
    out.mkdir()
    os.mkfifo(out / "summary.md")
    argv = ["bench", "--scenarios", "S1", "--planners", "greedy", "--instances", "1", "--jobs", "1", "--quiet",
            "--out", str(out)]
    line = one_line_exit_2(capsys, argv)
    assert "--out" in line and "FIFO" in line
    assert sorted(p.name for p in out.iterdir()) == ["summary.md"]  # no run, nothing written
    (out / "summary.md").unlink()
    capsys.readouterr()
    assert main(argv) == 0 and main(argv) == 0  # an output folder keeps working (a resume)
    assert (out / "results.csv").is_file() and (out / "summary.md").is_file()


def _launch(*argv, timeout=60):
    return subprocess.run([sys.executable, str(LAUNCH), *argv, "--discovery-timeout", "20", "--timeout", "60"],
                          capture_output=True, text=True, timeout=timeout)


def test_launch_swarm_refuses_an_output_that_is_special_or_its_input_before_it_starts(tmp_path, instance_file):
    run = tmp_path / "run"
    (run / "logs").mkdir(parents=True)
    os.mkfifo(run / "schedule.json")
    r = _launch(str(instance_file), "-o", str(run), "--planner", "greedy")
    lines = r.stderr.strip().splitlines()
    assert r.returncode == 2 and len(lines) == 1 and "-o" in lines[0] and "FIFO" in lines[0], r.stderr
    assert (run / "schedule.json").is_fifo() and not (run / "instance.json").exists()  # not unlinked, nothing written
    (run / "schedule.json").unlink()
    os.mkfifo(run / "logs" / "uav_3.log")
    r = _launch(str(instance_file), "-o", str(run), "--planner", "greedy")
    assert r.returncode == 2 and "-o" in r.stderr and "FIFO" in r.stderr, r.stderr
    (run / "logs" / "uav_3.log").unlink()
    mine = run / "metrics.json"  # an instance kept where the mission writes its metrics
    mine.write_bytes(instance_file.read_bytes())
    r = _launch(str(mine), "-o", str(run), "--planner", "greedy")
    assert r.returncode == 2 and "-o" in r.stderr and "input" in r.stderr, r.stderr
    assert mine.read_bytes() == instance_file.read_bytes()  # the old launcher unlinked it as a stale output
    before = instance_file.read_bytes()
    for record in (instance_file, run / "schedule.json"):
        r = _launch(str(instance_file), "-o", str(run), "--planner", "greedy", "--record", str(record))
        lines = r.stderr.strip().splitlines()
        assert r.returncode == 2 and len(lines) == 1 and "--record" in lines[0], r.stderr
    assert instance_file.read_bytes() == before


@pytest.mark.skipif(__import__("importlib").util.find_spec("zenoh") is None, reason="needs eclipse-zenoh")
def test_launch_swarm_flies_again_in_its_own_folder_keeping_its_instance(tmp_path, instance_file):
    run = tmp_path / "run"
    run.mkdir()
    inst = run / "instance.json"
    inst.write_bytes(instance_file.read_bytes())
    inst.chmod(0o640)
    ino = inst.stat().st_ino
    r = _launch(str(inst), "-o", str(run), "--planner", "greedy", "--transport", "zenoh", timeout=120)
    assert r.returncode == 0, r.stderr[-2000:]
    assert inst.stat().st_ino == ino and inst.read_bytes() == instance_file.read_bytes()  # not rewritten
    assert (run / "schedule.json").is_file() and (run / "metrics.json").is_file()


def test_a_long_value_keeps_both_ends_in_the_error_line():
    from hetuav_ros.core.errors import InputError

    path = "run/" + "deep/" * 30 + "logs/uav_3.log"
    line = str(InputError("output", path, "is a FIFO"))
    assert "uav_3.log" in line and line.startswith("output = 'run/deep/") and "..." in line
    assert "\n" not in line and len(line) < 140
