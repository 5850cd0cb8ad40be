"""The section 4.3 network (torch): shapes, masking, permutation behaviour, variants."""

from __future__ import annotations

import numpy as np
import pytest

torch = pytest.importorskip("torch")
torch.set_num_threads(1)  # small tensors: extra threads only contend (2 shared cores)

from hetuav_ros.policy.features import Frame, collate  # noqa: E402
from hetuav_ros.policy.network import ActorCritic, to_torch  # noqa: E402
from hetuav_ros.policy.spec import ModelConfig, param_shapes  # noqa: E402

SMALL = dict(d_model=32, n_heads=4, ff_hidden=48)
VARIANTS = [{}, {"use_lstm": False}, {"use_attention": False}, {"n_layers": 2}]


def rand_frame(rng, p, n, cfg, me=None):
    t = rng.normal(size=(p + 1, cfg.task_in)).astype(np.float32)
    u = rng.normal(size=(n, cfg.uav_in)).astype(np.float32)
    tv = rng.random(p + 1) < 0.8
    tv[0] = True
    me = int(rng.integers(n)) if me is None else me
    uv = rng.random(n) < 0.8
    uv[me] = True
    legal = tv & (rng.random(p + 1) < 0.5)
    legal[0] = True
    return Frame(t, u, tv, uv, legal, me)


def model(**kw):
    torch.manual_seed(0)
    return ActorCritic(ModelConfig(**{**SMALL, **kw})).eval()


@pytest.mark.parametrize("kw", VARIANTS)
def test_param_shapes_match_state_dict(kw):
    cfg = ModelConfig(**{**SMALL, **kw})
    m = ActorCritic(cfg)
    assert {k: tuple(v.shape) for k, v in m.state_dict().items()} == param_shapes(cfg)
    assert list(m.state_dict()) == list(param_shapes(cfg))


@pytest.mark.parametrize("kw", VARIANTS)
def test_shapes_and_masking_random_sizes(kw):
    rng = np.random.default_rng(1)
    m = model(**kw)
    for _ in range(5):
        frames = [rand_frame(rng, int(rng.integers(1, 40)), int(rng.integers(1, 30)), m.cfg) for _ in range(4)]
        b = collate(frames)
        with torch.no_grad():
            logits, values, (h, c) = m(to_torch(b))
        P = b["tasks"].shape[1]
        assert logits.shape == (4, 1, P) and values.shape == (4, 1) and h.shape == (4, 32) and c.shape == (4, 32)
        lg = logits[:, 0].numpy()
        assert np.all(np.isneginf(lg[~b["legal"]]))
        assert np.all(np.isfinite(lg[b["legal"]]))
        probs = torch.softmax(logits[:, 0], -1).numpy()
        assert not np.isnan(probs).any()
        np.testing.assert_allclose(probs.sum(-1), 1.0, rtol=1e-5)
        assert np.all(probs[~b["legal"]] == 0)


def test_padding_does_not_change_outputs():
    rng = np.random.default_rng(2)
    m = model()
    small = rand_frame(rng, 5, 4, m.cfg)
    big = rand_frame(rng, 30, 20, m.cfg)
    with torch.no_grad():
        alone, v_alone, _ = m(to_torch(collate([small])))
        both, v_both, _ = m(to_torch(collate([small, big])))
    torch.testing.assert_close(both[0, 0, :6], alone[0, 0], rtol=1e-5, atol=1e-5)
    assert torch.all(torch.isneginf(both[0, 0, 6:]))
    torch.testing.assert_close(v_both[0], v_alone[0], rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("kw", [{}, {"use_attention": False}])
def test_permuting_tasks_permutes_logits(kw):
    rng = np.random.default_rng(3)
    m = model(**kw)
    f = rand_frame(rng, 12, 7, m.cfg)
    perm = np.concatenate([[0], 1 + rng.permutation(12)])  # the base row stays row 0
    g = Frame(f.tasks[perm], f.uavs, f.task_valid[perm], f.uav_valid, f.legal[perm], f.me)
    with torch.no_grad():
        a, va, _ = m(to_torch(collate([f])))
        b, vb, _ = m(to_torch(collate([g])))
    torch.testing.assert_close(b[0, 0], a[0, 0][perm], rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(vb, va, rtol=1e-4, atol=1e-5)


@pytest.mark.parametrize("kw", [{}, {"use_attention": False}])
def test_permuting_uavs_changes_nothing(kw):
    rng = np.random.default_rng(4)
    m = model(**kw)
    f = rand_frame(rng, 10, 9, m.cfg)
    perm = rng.permutation(9)
    inv = np.argsort(perm)
    g = Frame(f.tasks, f.uavs[perm], f.task_valid, f.uav_valid[perm], f.legal, int(inv[f.me]))
    with torch.no_grad():
        a, va, _ = m(to_torch(collate([f])))
        b, vb, _ = m(to_torch(collate([g])))
    torch.testing.assert_close(b, a, rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(vb, va, rtol=1e-4, atol=1e-5)


def test_packed_sequences_equal_step_by_step():
    """Re-running whole sequences from a stored state = stepping the LSTM decision by decision."""
    rng = np.random.default_rng(5)
    m = model()
    lengths = [3, 1, 4]
    seqs = [[rand_frame(rng, 6, 5, m.cfg) for _ in range(L)] for L in lengths]
    h0 = torch.randn(3, 32)
    c0 = torch.randn(3, 32)
    # step by step
    step_logits, step_values = [], []
    with torch.no_grad():
        for b, seq in enumerate(seqs):
            h, c = h0[b:b + 1], c0[b:b + 1]
            for f in seq:
                lg, v, (h, c) = m(to_torch(collate([f])), (h, c))
                step_logits.append(lg[0, 0])
                step_values.append(v[0, 0])
        flat = collate([f for seq in seqs for f in seq])
        valid = torch.zeros(3, 4, dtype=torch.bool)
        for b, L in enumerate(lengths):
            valid[b, :L] = True
        lg, v, _ = m(to_torch(flat, add_time=False), (h0, c0), valid)
    torch.testing.assert_close(lg, torch.stack(step_logits), rtol=1e-4, atol=1e-5)
    torch.testing.assert_close(v, torch.stack(step_values), rtol=1e-4, atol=1e-5)


def test_lstm_state_matters_and_no_lstm_ignores_it():
    rng = np.random.default_rng(6)
    f = collate([rand_frame(rng, 8, 6, ModelConfig(**SMALL))])
    s = (torch.randn(1, 32), torch.randn(1, 32))
    for kw, differs in (({}, True), ({"use_lstm": False}, False)):
        m = model(**kw)
        with torch.no_grad():
            a, _, _ = m(to_torch(f))
            b, _, _ = m(to_torch(f), s)
        assert (not torch.allclose(a, b)) == differs


def test_no_legal_action_is_caught():
    rng = np.random.default_rng(7)
    m = model()
    f = rand_frame(rng, 5, 4, m.cfg)
    f.legal[:] = False
    with pytest.raises(FloatingPointError):
        with torch.no_grad():
            m(to_torch(collate([f])))


def test_model_config_checks():
    from hetuav_ros.core.errors import InputError
    with pytest.raises(InputError):
        ModelConfig(d_model=30, n_heads=8)
    with pytest.raises(InputError):
        ModelConfig.from_dict({"d_model": 64, "bogus": 1})
