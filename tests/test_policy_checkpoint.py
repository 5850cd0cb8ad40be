"""The policy file format: round trip and one-line errors on bad files."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from hetuav_ros.core.errors import InputError
from hetuav_ros.policy.checkpoint import Checkpoint, load_checkpoint, save_checkpoint
from hetuav_ros.policy.numpy_policy import load_policy
from hetuav_ros.policy.spec import ModelConfig, param_shapes

CFG = ModelConfig(d_model=32, n_heads=4, ff_hidden=48)


def random_weights(cfg=CFG, seed=0):
    rng = np.random.default_rng(seed)
    return {k: (rng.normal(size=s) * 0.1).astype(np.float32) for k, s in param_shapes(cfg).items()}


@pytest.fixture
def good(tmp_path):
    path = tmp_path / "p.npz"
    w = random_weights()
    opt = {"step": 7, "exp_avg": [np.ones(s, np.float32) for s in param_shapes(CFG).values()],
           "exp_avg_sq": [np.zeros(s, np.float32) for s in param_shapes(CFG).values()]}
    save_checkpoint(path, Checkpoint(CFG, w, {"lr": 3e-4}, {"update": 3}, opt, {"note": "x"}))
    return path, w


def test_round_trip(good):
    path, w = good
    ck = load_checkpoint(path)
    assert ck.model == CFG and ck.train == {"lr": 3e-4} and ck.state == {"update": 3} and ck.info == {"note": "x"}
    assert list(ck.weights) == list(param_shapes(CFG))
    for k in w:
        np.testing.assert_array_equal(ck.weights[k], w[k])
    assert ck.optimizer["step"] == 7 and len(ck.optimizer["exp_avg"]) == len(w)
    pol = load_policy(path)
    assert pol.cfg == CFG


def test_torch_round_trip(tmp_path):
    torch = pytest.importorskip("torch")
    from hetuav_ros.policy.network import ActorCritic, model_from_checkpoint, model_weights
    m = ActorCritic(CFG)
    save_checkpoint(tmp_path / "m.npz", Checkpoint(CFG, model_weights(m)))
    m2 = model_from_checkpoint(load_checkpoint(tmp_path / "m.npz"))
    for (k, a), (_, b) in zip(m.state_dict().items(), m2.state_dict().items()):
        assert torch.equal(a, b), k


def _one_line(err: InputError, path) -> str:
    msg = str(err)
    assert "\n" not in msg and str(path) in msg
    return msg


def test_missing_file(tmp_path):
    with pytest.raises(InputError) as e:
        load_policy(tmp_path / "nope.npz")
    assert "no such file" in _one_line(e.value, tmp_path / "nope.npz")


@pytest.mark.parametrize("keep", [0.1, 0.5, 0.9, 0.999])
def test_truncated(good, keep):
    path, _ = good
    data = path.read_bytes()
    path.write_bytes(data[:int(len(data) * keep)])
    with pytest.raises(InputError) as e:
        load_policy(path)
    _one_line(e.value, path)


def test_corrupt_weights_fail_the_checksum(good):
    path, _ = good
    data = bytearray(path.read_bytes())
    # flip bytes inside the first weight array's data (after its npy header)
    with zipfile.ZipFile(path) as z:
        info = z.getinfo("w/task_embed.weight.npy")
    off = info.header_offset + 30 + len(info.filename) + 200
    data[off:off + 8] = b"\x7f" * 8
    path.write_bytes(bytes(data))
    with pytest.raises(InputError) as e:
        load_policy(path)
    msg = _one_line(e.value, path)
    assert "checksum" in msg or "corrupt" in msg or "NaN" in msg


def test_not_a_policy_file(tmp_path):
    p = tmp_path / "other.npz"
    np.savez(p, a=np.zeros(3))
    with pytest.raises(InputError) as e:
        load_policy(p)
    assert "metadata" in _one_line(e.value, p)
    p.write_text("hello")
    with pytest.raises(InputError) as e:
        load_policy(p)
    _one_line(e.value, p)


def _rewrite_meta(path, change):
    with np.load(path) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(bytes(arrays["__meta__"]).decode())
    change(meta)
    arrays["__meta__"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
    np.savez(path, **arrays)


def test_newer_version(good):
    path, _ = good
    _rewrite_meta(path, lambda m: m.update(version=99))
    with pytest.raises(InputError) as e:
        load_policy(path)
    assert "version" in _one_line(e.value, path)


def test_mismatched_model_dimensions(good):
    path, _ = good
    _rewrite_meta(path, lambda m: m["model"].update(d_model=64, n_heads=4))
    with pytest.raises(InputError) as e:
        load_policy(path)
    assert "shape" in _one_line(e.value, path)
    _rewrite_meta(path, lambda m: m["model"].update(use_lstm=False))
    with pytest.raises(InputError) as e:
        load_policy(path)
    assert "parameter names" in _one_line(e.value, path)


def test_save_refuses_mismatched_weights(tmp_path):
    w = random_weights()
    w["task_embed.weight"] = np.zeros((3, 3), np.float32)
    with pytest.raises(InputError):
        save_checkpoint(tmp_path / "x.npz", Checkpoint(CFG, w))
    assert not (tmp_path / "x.npz").exists() and not list(tmp_path.iterdir())


def test_input_layouts_and_widening_keep_the_outputs():
    """A version-1 policy (files from before the targets were observed) reads version-1
    frames; widened to version 2 with zero weights on the added inputs it gives the same
    logits, values and states on version-2 frames of the same observation."""
    from hetuav_ros.core.generator import generate_scenario
    from hetuav_ros.core.observation import ObservationBuilder
    from hetuav_ros.core.simulator import Simulator
    from hetuav_ros.policy.features import collate, frame_from_observation, widen_input_weights
    from hetuav_ros.policy.numpy_policy import NumpyPolicy

    inst = generate_scenario("S2", 3)
    sim = Simulator(inst, seed=3)
    rng = np.random.default_rng(0)
    for _ in range(25):  # into the mission: UAVs flying to, waiting at and executing tasks
        v = sim.view()
        sim.act(int(rng.choice(np.flatnonzero(v.mask))))
    view = sim.view()
    obs = ObservationBuilder(inst, time_scale=10.0).build(view)
    v1, v2 = (ModelConfig(d_model=32, n_heads=4, ff_hidden=48, obs_version=k) for k in (1, 2))
    f1 = frame_from_observation(obs, view.uav, inst.d, inst.dim, version=1)
    f2 = frame_from_observation(obs, view.uav, inst.d, inst.dim, version=2)
    assert (f1.tasks.shape[1], f1.uavs.shape[1]) == (v1.task_in, v1.uav_in)
    assert (f2.tasks.shape[1], f2.uavs.shape[1]) == (v2.task_in, v2.uav_in) == (v1.task_in + 1, v1.uav_in + 3)
    np.testing.assert_array_equal(f2.tasks[:, :v1.task_in], f1.tasks)
    np.testing.assert_array_equal(f2.uavs[:, :v1.uav_in], f1.uavs)
    assert f2.tasks[:, -1].any() and f2.uavs[:, -3:].any(), "the added columns carry information"
    w1 = random_weights(v1, seed=4)
    w2 = widen_input_weights(w1, v1.d_max, v1.dim_max, 1, 2)
    assert {k: v.shape for k, v in w2.items()} == param_shapes(v2)
    h = np.zeros((1, 32), np.float32)
    out1 = NumpyPolicy(v1, w1).forward(collate([f1]), (h, h))
    out2 = NumpyPolicy(v2, w2).forward(collate([f2]), (h, h))
    np.testing.assert_allclose(out1[0], out2[0], atol=1e-6)
    np.testing.assert_allclose(out1[1], out2[1], atol=1e-6)
    with pytest.raises(InputError, match="obs_version"):
        widen_input_weights(w2, v1.d_max, v1.dim_max, 2, 1)
    with pytest.raises(InputError, match="obs_version"):
        ModelConfig(obs_version=3)


def test_files_without_an_input_layout_are_version_1():
    """Policy files written before ``obs_version`` existed (the stage-3 policy of policies/README.md among them)
    store model dimensions without it: they load as layout 1, new configs are layout 2."""
    d = ModelConfig().to_dict()
    assert d.pop("obs_version") == 2
    assert ModelConfig.from_dict(d).obs_version == 1
    assert ModelConfig.from_dict({**d, "obs_version": 2}).obs_version == 2
