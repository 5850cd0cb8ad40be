"""The torch-free numpy forward pass matches the torch network within 1e-5."""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from hetuav_ros.policy.features import collate

torch = pytest.importorskip("torch")
torch.set_num_threads(1)  # small tensors: extra threads only contend (2 shared cores)

from hetuav_ros.policy.network import ActorCritic, model_weights, to_torch  # noqa: E402
from hetuav_ros.policy.numpy_policy import NumpyPolicy  # noqa: E402
from hetuav_ros.policy.spec import ModelConfig  # noqa: E402

from test_policy_network import rand_frame  # noqa: E402


@pytest.mark.parametrize("kw", [{}, {"use_lstm": False}, {"use_attention": False}, {"n_layers": 2, "d_model": 64}])
def test_parity_random_sizes(kw):
    """Default dimensions (d = 128, 8 heads) and the variants; random sizes, masks and states."""
    rng = np.random.default_rng(11)
    cfg = ModelConfig(**kw)
    torch.manual_seed(1)
    m = ActorCritic(cfg).eval()
    npol = NumpyPolicy(cfg, model_weights(m))
    for trial in range(4):
        B = int(rng.integers(1, 5))
        frames = [rand_frame(rng, int(rng.integers(1, 52)), int(rng.integers(1, 51)), cfg) for _ in range(B)]
        b = collate(frames)
        h = rng.normal(size=(B, cfg.d_model)).astype(np.float32)
        c = rng.normal(size=(B, cfg.d_model)).astype(np.float32)
        with torch.no_grad():
            lt, vt, (ht, ct) = m(to_torch(b), (torch.from_numpy(h), torch.from_numpy(c)))
        ln, vn, (hn, cn) = npol.forward(b, (h, c))
        lt = lt[:, 0].numpy()
        assert np.array_equal(np.isfinite(lt), np.isfinite(ln))
        fin = np.isfinite(lt)
        np.testing.assert_allclose(ln[fin], lt[fin], atol=1e-5, rtol=0)
        np.testing.assert_allclose(vn, vt[:, 0].numpy(), atol=1e-5, rtol=0)
        np.testing.assert_allclose(hn, ht.numpy(), atol=1e-5, rtol=0)
        np.testing.assert_allclose(cn, ct.numpy(), atol=1e-5, rtol=0)
        pt = torch.softmax(torch.from_numpy(lt), -1).numpy()
        from hetuav_ros.policy.numpy_policy import softmax
        np.testing.assert_allclose(softmax(ln), pt, atol=1e-5)


def test_inference_imports_no_torch_and_no_scipy():
    """A UAV process loading the policy and deciding never imports torch, nor scipy (0.19 s
    of imports per process, which a 50-UAV swarm paid on 2 cores before discovery)."""
    code = ("import sys; import hetuav_ros.policy.numpy_policy, hetuav_ros.training.rollout, hetuav_ros.planners.policy; "
            "from hetuav_ros.planners import get_planner, run_episode; "
            "from hetuav_ros.core.generator import generate_scenario; "
            "run_episode(generate_scenario('S1', 0), get_planner('policy'), seed=0); "
            "print('torch' in sys.modules, 'scipy' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "False False"


def test_numpy_sigmoid_matches_the_logistic_function():
    from hetuav_ros.policy.numpy_policy import expit

    x = np.linspace(-120, 120, 48001, dtype=np.float32)
    exact = 1.0 / (1.0 + np.exp(-x.astype(np.float64)))
    y = expit(x)
    assert y.dtype == np.float32 and np.all(np.isfinite(y))
    np.testing.assert_allclose(y, exact, atol=2e-7, rtol=0)
