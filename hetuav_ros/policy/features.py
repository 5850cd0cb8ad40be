"""From an ``Observation`` (core/observation.py) to the network's input rows (numpy only).

The network sees the NEWEST frame of the observation window (see ``network.py`` for why
the older frames need not be re-encoded: they were the newest frames of this UAV's
previous decisions and already went through its LSTM). To let ONE policy serve every
scenario, the skill columns are zero-padded to ``d_max`` skills and the coordinates to
``dim_max`` axes; two flags the network cannot otherwise see are appended.

Task input row (``task_width(d_max, dim_max, version)`` = 2 d_max + dim_max + 5 columns,
+1 in version 2)::

    0 .. d_max-1                 req  (initial requirement, padded)
    d_max .. 2 d_max-1           rem  (remaining requirement, padded)
    2 d_max .. +dim_max-1        dx, dy, dz (padded with 0)
    2 d_max+dim_max ..           t_exec, t_flight, done   (as in the observation)
    2 d_max+dim_max+3            is_base  (row 0)
    2 d_max+dim_max+4            legal    (the decision mask of that frame)
    2 d_max+dim_max+5            t_gather (version 2 only)

UAV input row (``uav_width(d_max, dim_max, version)`` = d_max + dim_max + 5 columns,
+dim_max in version 2)::

    0 .. d_max-1                 skill (padded)
    d_max .. d_max+2             rem_exec, rem_flight, waiting
    d_max+3 .. +dim_max-1        dx, dy, dz (padded)
    d_max+3+dim_max              executing
    d_max+4+dim_max              is_self  (the deciding UAV's row)
    d_max+5+dim_max ..           tdx, tdy, tdz (padded; version 2 only)

**Versions** (``ModelConfig.obs_version``). Version 1 is the input of the policies trained
before the observation had the UAVs' targets; version 2 adds ``t_gather`` and the targets
(``core/observation.py``) as the LAST columns, so a version-1 policy widened with zero
weights on them (``widen_input_weights``) computes exactly what it computed before.

A ``Frame`` also carries the validity masks (padding rows in a batch are invalid) and
the deciding UAV's row index. ``collate`` pads frames of different sizes into one batch.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from ..core.errors import InputError
from ..core.observation import Observation

D_MAX = 8
"""Default maximum number of skills one policy handles (S1 has 3, S2-S4 have 5)."""
DIM_MAX = 3
"""Default maximum number of space axes (instances are 2-D or 3-D)."""


OBS_VERSIONS = (1, 2)
"""Input layouts a policy can have (module docstring); new policies use the last."""


def task_width(d_max: int, dim_max: int, version: int = OBS_VERSIONS[-1]) -> int:
    return 2 * d_max + dim_max + 5 + (version >= 2)


def uav_width(d_max: int, dim_max: int, version: int = OBS_VERSIONS[-1]) -> int:
    return d_max + dim_max + 5 + (dim_max if version >= 2 else 0)


def widen_input_weights(weights: dict, d_max: int, dim_max: int, old: int, new: int) -> dict:
    """The weights of a version-``old`` policy as a version-``new`` one: the embedding
    matrices get zero columns for the added inputs, so the outputs are unchanged."""
    if old == new:
        return dict(weights)
    if not (old in OBS_VERSIONS and new in OBS_VERSIONS and old < new):
        raise InputError("model.obs_version", old, f"cannot be widened to {new}")
    out = dict(weights)
    for name, width in (("task_embed.weight", task_width(d_max, dim_max, new)),
                        ("uav_embed.weight", uav_width(d_max, dim_max, new))):
        w = np.asarray(weights[name])
        out[name] = np.concatenate([w, np.zeros((w.shape[0], width - w.shape[1]), dtype=w.dtype)], axis=1)
    return out


@dataclass
class Frame:
    """The network input of one decision (no batch axis)."""

    tasks: np.ndarray
    """(p+1, task_width) float32."""
    uavs: np.ndarray
    """(n, uav_width) float32."""
    task_valid: np.ndarray
    """(p+1,) bool: row is a visible task or the base."""
    uav_valid: np.ndarray
    """(n,) bool: UAV not failed."""
    legal: np.ndarray
    """(p+1,) bool: the decision mask."""
    me: int
    """Row of the deciding UAV."""


def frame_from_observation(obs: Observation, me: int, d: int, dim: int,
                           d_max: int = D_MAX, dim_max: int = DIM_MAX, version: int = OBS_VERSIONS[-1]) -> Frame:
    """The newest frame of ``obs`` (UAV ``me`` deciding, instance with d skills, dim axes),
    in input layout ``version``."""
    if d > d_max:
        raise InputError("instance.d", d, f"this policy handles at most d_max = {d_max} skills")
    if dim > dim_max:
        raise InputError("instance.dim", dim, f"this policy handles at most dim_max = {dim_max} axes")
    t = obs.tasks[-1]                      # (p+1, 2d+dim+4)
    u = obs.uavs[-1]                       # (n, d+4+2dim)
    legal = obs.mask[-1]
    p1, n = t.shape[0], u.shape[0]
    tasks = np.zeros((p1, task_width(d_max, dim_max, version)), dtype=np.float32)
    tasks[:, :d] = t[:, :d]
    tasks[:, d_max:d_max + d] = t[:, d:2 * d]
    c = 2 * d_max
    tasks[:, c:c + dim] = t[:, 2 * d:2 * d + dim]
    c += dim_max
    tasks[:, c:c + 3] = t[:, 2 * d + dim:2 * d + dim + 3]
    tasks[0, c + 3] = 1.0
    tasks[:, c + 4] = legal
    if version >= 2:
        tasks[:, c + 5] = t[:, 2 * d + dim + 3]
    uavs = np.zeros((n, uav_width(d_max, dim_max, version)), dtype=np.float32)
    uavs[:, :d] = u[:, :d]
    uavs[:, d_max:d_max + 3] = u[:, d:d + 3]
    c = d_max + 3
    uavs[:, c:c + dim] = u[:, d + 3:d + 3 + dim]
    uavs[:, c + dim_max] = u[:, d + 3 + dim]
    uavs[me, c + dim_max + 1] = 1.0
    if version >= 2:
        c += dim_max + 2
        uavs[:, c:c + dim] = u[:, d + 4 + dim:d + 4 + 2 * dim]
    return Frame(tasks, uavs, obs.task_visible[-1].copy(), obs.uav_visible[-1].copy(), legal.copy(), int(me))


def collate(frames: list[Frame]) -> dict[str, np.ndarray]:
    """Pad frames to the largest (p+1, n) and stack them: arrays with a leading batch axis B.

    Padding rows are zero with ``*_valid`` False and ``legal`` False, so they never get
    attention weight nor probability.
    """
    B = len(frames)
    P = max(f.tasks.shape[0] for f in frames)
    N = max(f.uavs.shape[0] for f in frames)
    ft, fu = frames[0].tasks.shape[1], frames[0].uavs.shape[1]
    out = {
        "tasks": np.zeros((B, P, ft), dtype=np.float32),
        "uavs": np.zeros((B, N, fu), dtype=np.float32),
        "task_valid": np.zeros((B, P), dtype=bool),
        "uav_valid": np.zeros((B, N), dtype=bool),
        "legal": np.zeros((B, P), dtype=bool),
        "me": np.zeros(B, dtype=np.int64),
    }
    for b, f in enumerate(frames):
        p1, n = f.tasks.shape[0], f.uavs.shape[0]
        out["tasks"][b, :p1] = f.tasks
        out["uavs"][b, :n] = f.uavs
        out["task_valid"][b, :p1] = f.task_valid
        out["uav_valid"][b, :n] = f.uav_valid
        out["legal"][b, :p1] = f.legal
        out["me"][b] = f.me
    return out
