"""Expert iteration: the look-ahead labeller, the on-disk dataset, the fit on it."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from hetuav_ros.core.errors import InputError
from hetuav_ros.core.generator import generate_scenario
from hetuav_ros.core.observation import ObservationBuilder
from hetuav_ros.core.simulator import Simulator
from hetuav_ros.planners import run_episode
from hetuav_ros.planners.lookahead import LookaheadPlanner
from hetuav_ros.policy.checkpoint import load_checkpoint
from hetuav_ros.policy.features import collate
from hetuav_ros.policy.numpy_policy import NumpyPolicy, softmax
from hetuav_ros.training.expert_data import open_dataset
from hetuav_ros.training.expert_label import LabelConfig, label, label_mission, make_labeller

SAMPLE = Path(__file__).parent / "data" / "expert_sample"


def test_the_labels_are_what_the_policy_builds_for_the_same_view_and_rebuild_its_lstm():
    la = make_labeller("lookahead:base=earliest")
    m = label_mission(la, "S1", "paper", 17)
    inst = generate_scenario("S1", 17, fleet="paper")
    # the mission is the one run_episode flies with the look-ahead
    assert m.makespan == run_episode(inst, LookaheadPlanner(base="earliest"), seed=17).metrics["makespan"]
    cfg = la.policy.cfg
    net = NumpyPolicy.from_checkpoint(load_checkpoint(la.policy.path))
    builders = [ObservationBuilder(inst, cfg.window, cfg.time_scale) for _ in range(inst.n)]
    h, c = net.initial_state(inst.n)
    sim = Simulator(inst, seed=17)
    k = 0
    while not sim.done:
        view = sim.view()
        u = int(view.uav)
        assert m.uav[k] == u
        frame = cfg.frame(builders[u].build(view), u, inst)
        np.testing.assert_array_equal(m.tasks[k], frame.tasks)
        np.testing.assert_array_equal(m.uavs[k], frame.uavs)
        np.testing.assert_array_equal(m.legal[k], frame.legal)
        np.testing.assert_array_equal(m.task_valid[k], frame.task_valid)
        np.testing.assert_array_equal(m.uav_valid[k], frame.uav_valid)
        assert m.me[k] == u and m.legal[k][m.action[k]]
        # the UAV's sequence of stored frames from the zero state gives the prior's probabilities
        logits, _, (h1, c1) = net.forward(collate([frame]), (h[u:u + 1], c[u:u + 1]))
        h[u], c[u] = h1[0], c1[0]
        np.testing.assert_allclose(m.prior[k], softmax(logits)[0], atol=1e-6)
        if len(m.cand_action[k]) > 1:
            assert m.cand_action[k][0] == m.base_action[k] and m.action[k] in m.cand_action[k]
            best = min(range(len(m.cand_cost[k])), key=lambda i: (m.cand_cost[k][i], m.cand_finish[k][i], i))
            assert m.cand_action[k][best] == m.action[k]
        sim.act(m.action[k])
        k += 1
    assert k == m.decisions and m.searched > 0 and m.reward < -m.makespan + 1e-9
    assert sum(m.rollbacks) == int(sim.rollbacks.sum())


def cfg_for(root: Path, **kw) -> LabelConfig:
    return LabelConfig(dataset=str(root), streams="S1", workers=0, progress=False, **kw)


def test_the_dataset_appends_resumes_without_relabelling_and_refuses_corrupt_input(tmp_path):
    root = tmp_path / "ds"
    st = label(cfg_for(root, missions=2, shard_decisions=1))
    assert st["missions"] == 2 and not st["interrupted"]
    ds = open_dataset(root)
    assert ds.done_seeds() == {("S1", "paper", 0), ("S1", "paper", 1)}
    assert len(ds.shards) == 2 and ds.manifest["counts"]["decisions"] == st["decisions"]
    label(cfg_for(root, missions=2))                      # resumes: the next seeds, one more shard
    ds = open_dataset(root)
    assert ds.done_seeds() == {("S1", "paper", k) for k in range(4)} and len(ds.shards) == 3
    assert len(ds.manifest["generations"]) == 1
    arrays = ds.read()
    assert sum(len(a["ep_seed"]) for a in arrays) == 4
    assert sum(len(a["uav"]) for a in arrays) == ds.manifest["counts"]["decisions"]
    # an interrupted write: a shard the manifest does not list, a temporary file: removed on open
    (root / "shard-000009.npz").write_bytes(b"partial")
    (root / ".shard-000010.npz.abc.tmp").write_bytes(b"partial")
    open_dataset(root)
    assert not (root / "shard-000009.npz").exists() and not (root / ".shard-000010.npz.abc.tmp").exists()
    # a corrupt shard: one line naming the file and the field
    shard = root / ds.shards[1]["file"]
    data = bytearray(shard.read_bytes())
    data[len(data) // 2] ^= 0xFF
    shard.write_bytes(bytes(data))
    with pytest.raises(InputError) as e:
        open_dataset(root).read()
    assert str(shard) in str(e.value) and "sha256" in str(e.value) and "\n" not in str(e.value)
    # a manifest of another version
    m = json.loads((root / "manifest.json").read_text())
    m["version"] = 99
    (root / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputError) as e:
        open_dataset(root)
    assert "manifest.json" in str(e.value) and "version = 99" in str(e.value)


def test_another_policy_opens_a_new_generation_and_labels_new_seeds(tmp_path, policy_file):
    root = tmp_path / "ds"
    label(cfg_for(root, missions=1))
    label(cfg_for(root, missions=1, policy=str(policy_file)))
    ds = open_dataset(root)
    assert [sh["generation"] for sh in ds.shards] == [0, 1]
    assert ds.done_seeds() == {("S1", "paper", 0), ("S1", "paper", 1)}
    a, b = (g["settings"]["policy_sha256"] for g in ds.manifest["generations"])
    assert a != b


def test_two_worker_processes_label_their_own_seeds(tmp_path):
    root = tmp_path / "ds"
    st = label(LabelConfig(dataset=str(root), streams="S1,S2", workers=2, missions=4, progress=False))
    assert st["missions"] == 4
    assert open_dataset(root).done_seeds() == {("S1", "paper", 0), ("S1", "paper", 1), ("S2", "paper", 0),
                                               ("S2", "paper", 1)}


def test_bad_options_are_one_line():
    with pytest.raises(InputError, match="--streams"):
        LabelConfig(streams="S9").check()
    with pytest.raises(InputError, match="training seeds only"):
        LabelConfig(seed_end=2_000_000).check()
    with pytest.raises(InputError, match="look-ahead"):
        make_labeller("greedy")


def test_the_policy_target_puts_the_choice_first_and_nothing_off_the_candidates():
    from hetuav_ros.training.expert_fit import policy_target
    t = policy_target(np.array([3, 1, 4]), np.array([20.0, 19.5, 19.5]), 1, 6, 1.0, 0.5)
    assert t.sum() == pytest.approx(1.0) and int(np.argmax(t)) == 1
    assert t[0] == t[2] == t[5] == 0 and t[4] > t[3] > 0
    assert policy_target(np.array([2]), np.array([9.0]), 2, 4, 1.0, 0.5).tolist() == [0, 0, 1, 0]


def test_the_fit_reduces_the_loss_on_the_committed_sample_and_writes_a_policy_file(tmp_path):
    pytest.importorskip("torch")
    from hetuav_ros.training.expert_fit import FitConfig, fit
    cfg = FitConfig(dataset=str(SAMPLE), run_dir=str(tmp_path), exp_name="fit", epochs=3, learning_rate=3e-4,
                    held_out_every=4, progress=False)
    run, rows = fit(cfg)
    assert [r["epoch"] for r in rows] == [0, 1, 2, 3]
    assert rows[-1]["train/ce"] < rows[1]["train/ce"] and rows[-1]["held/ce"] < rows[0]["held/ce"]
    assert rows[0]["held/choices"] > 50
    for name in ("checkpoint.npz", "policy.npz", "best.npz", "learning_curve.png", "progress.csv"):
        assert (run / name).is_file()
    pol = load_checkpoint(run / "policy.npz")      # the one policy file format: numpy inference reads it
    NumpyPolicy.from_checkpoint(pol)
    _, more = fit(FitConfig(**{**cfg.to_dict(), "epochs": 4, "resume": str(run / "checkpoint.npz")}))
    assert [r["epoch"] for r in more] == [4]


def test_a_fit_refuses_a_network_of_another_input_layout(tmp_path, policy_file):
    pytest.importorskip("torch")
    from hetuav_ros.training.expert_fit import FitConfig, fit
    ds = tmp_path / "ds"
    shutil.copytree(SAMPLE, ds)
    m = json.loads((ds / "manifest.json").read_text())
    m["layout"]["d_max"] = 5
    (ds / "manifest.json").write_text(json.dumps(m))
    with pytest.raises(InputError, match="input layout"):
        fit(FitConfig(dataset=str(ds), run_dir=str(tmp_path), progress=False, init_from=str(policy_file)))


def test_the_command_line_has_both_subcommands(capsys, tmp_path):
    from hetuav_ros.training.commands import main
    with pytest.raises(SystemExit) as e:
        main(["expert-label", "--help"])
    assert e.value.code == 0 and "--streams" in capsys.readouterr().out
    with pytest.raises(SystemExit) as e:
        main(["expert-fit", "--help"])
    assert e.value.code == 0 and "--temperature" in capsys.readouterr().out
    assert main(["expert-label", "--planner", "lookahead:time_limit=0.1", "--dataset", str(tmp_path / "x")]) == 2
    assert "time_limit" in capsys.readouterr().err
    assert main(["expert-fit", "--dataset", str(tmp_path / "none")]) == 2
    assert "not an expert dataset" in capsys.readouterr().err
