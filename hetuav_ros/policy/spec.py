"""The network's dimensions (``ModelConfig``) and its parameter names and shapes, torch-free.

``param_shapes(cfg)`` lists exactly the ``state_dict`` of ``network.ActorCritic(cfg)`` (a
test checks it), so a checkpoint can be checked, and run by ``numpy_policy``, without torch.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, fields
from typing import Any

from ..core.errors import InputError
from .features import D_MAX, DIM_MAX, OBS_VERSIONS, Frame, frame_from_observation, task_width, uav_width


@dataclass(frozen=True)
class ModelConfig:
    """Dimensions and variant of the network (stored in every checkpoint)."""

    d_model: int = 128
    """Embedding size d (paper: 128); also the LSTM hidden size."""
    n_heads: int = 8
    """Attention heads (paper: 8)."""
    ff_hidden: int = 256
    """Width of the gated feed-forward layer of each block."""
    n_layers: int = 1
    """Self-attention blocks in each of the task and UAV encoders (paper: 1)."""
    d_max: int = D_MAX
    """Most skills one policy handles; instances with fewer are zero-padded."""
    dim_max: int = DIM_MAX
    """Most space axes (2-D instances are padded with dz = 0)."""
    tanh_clip: float = 10.0
    """C of the pointer logits C tanh(.)."""
    use_lstm: bool = True
    """False = the w/o LSTM ablation."""
    use_attention: bool = True
    """False = the w/o Attention ablation (linear-projection fusion)."""
    window: int = 6
    """L of the observation builder the policy is fed with (section 4.1.1)."""
    time_scale: float = 10.0
    """The observation builder's time_scale: time columns are divided by it."""
    obs_version: int = OBS_VERSIONS[-1]
    """Input layout (``features``): 2 has the UAVs' targets and the tasks' gathering times;
    1 is the layout of the policies trained before them (a file without this field is 1)."""

    def __post_init__(self) -> None:
        for name in ("d_model", "n_heads", "ff_hidden", "n_layers", "d_max", "dim_max", "window"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, int) or v < 1:
                raise InputError(f"model.{name}", v, "must be an integer >= 1")
        if self.d_model % self.n_heads:
            raise InputError("model.n_heads", self.n_heads, f"must divide d_model = {self.d_model}")
        if self.obs_version not in OBS_VERSIONS:
            raise InputError("model.obs_version", self.obs_version, f"known input layouts: {OBS_VERSIONS}")
        if not (self.tanh_clip > 0 and self.time_scale > 0):
            raise InputError("model.tanh_clip/time_scale", (self.tanh_clip, self.time_scale), "must be > 0")

    @property
    def task_in(self) -> int:
        return task_width(self.d_max, self.dim_max, self.obs_version)

    @property
    def uav_in(self) -> int:
        return uav_width(self.d_max, self.dim_max, self.obs_version)

    def frame(self, obs, me: int, instance) -> Frame:
        """The network input of UAV ``me``'s observation ``obs`` of ``instance``, in this
        policy's padding and input layout."""
        return frame_from_observation(obs, me, instance.d, instance.dim, self.d_max, self.dim_max, self.obs_version)

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "ModelConfig":
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise InputError("model", unknown, f"unknown model fields; known: {', '.join(sorted(known))}")
        return cls(**{"obs_version": 1, **d})  # files from before the field have layout 1


def _linear(name: str, i: int, o: int, bias: bool = True) -> dict[str, tuple[int, ...]]:
    s = {f"{name}.weight": (o, i)}
    if bias:
        s[f"{name}.bias"] = (o,)
    return s


def _mha(name: str, d: int) -> dict[str, tuple[int, ...]]:
    s: dict[str, tuple[int, ...]] = {}
    for w in ("wq", "wk", "wv"):
        s.update(_linear(f"{name}.{w}", d, d, bias=False))
    s.update(_linear(f"{name}.wo", d, d))
    return s


def _block(name: str, d: int, ff: int, attention: bool) -> dict[str, tuple[int, ...]]:
    s = _mha(f"{name}.attn", d) if attention else {}
    s.update({f"{name}.ln1.weight": (d,), f"{name}.ln1.bias": (d,)})
    s.update(_linear(f"{name}.ff_a", d, ff))
    s.update(_linear(f"{name}.ff_b", d, ff))
    s.update(_linear(f"{name}.ff_out", ff, d))
    s.update({f"{name}.ln2.weight": (d,), f"{name}.ln2.bias": (d,)})
    return s


def param_shapes(cfg: ModelConfig) -> dict[str, tuple[int, ...]]:
    """Name -> shape of every parameter of ``ActorCritic(cfg)``, in ``state_dict`` order."""
    d, ff, att = cfg.d_model, cfg.ff_hidden, cfg.use_attention
    s: dict[str, tuple[int, ...]] = {}
    s.update(_linear("task_embed", cfg.task_in, d))
    s.update(_linear("uav_embed", cfg.uav_in, d))
    for k in range(cfg.n_layers):
        s.update(_block(f"task_enc.{k}", d, ff, att))
    for k in range(cfg.n_layers):
        s.update(_block(f"uav_enc.{k}", d, ff, att))
    if att:
        s.update(_block("cross_ut", d, ff, True))
        s.update(_block("cross_tu", d, ff, True))
        s.update(_mha("glimpse", d))
    else:
        s.update(_linear("fuse_ut", 2 * d, d))
        s.update(_linear("fuse_tu", 2 * d, d))
        s.update(_linear("fuse_glimpse", 2 * d, d))
    if cfg.use_lstm:
        s.update({"lstm.weight_ih_l0": (4 * d, d), "lstm.weight_hh_l0": (4 * d, d),
                  "lstm.bias_ih_l0": (4 * d,), "lstm.bias_hh_l0": (4 * d,)})
    else:
        s.update(_linear("temporal", d, d))
    s.update(_linear("actor_mlp.0", 3 * d, d))
    s.update(_linear("actor_mlp.2", d, d))
    s.update(_linear("ptr_q", d, d, bias=False))
    s.update(_linear("ptr_k", d, d, bias=False))
    s.update(_linear("critic.0", 2 * d, d))
    s.update(_linear("critic.2", d, 1))
    return s
