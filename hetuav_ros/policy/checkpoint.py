"""The one policy file format (torch-free): weights + model dimensions + training config.

A policy file is a ``.npz`` archive (numpy's zip of ``.npy`` arrays, no pickle) holding

- ``__meta__``: UTF-8 JSON as a uint8 array::

      {"format": "hetuav-policy", "version": 1,
       "model": {ModelConfig fields}, "train": {training config} or null,
       "state": {"update": .., "global_step": .., ...} (training progress),
       "params": [names, in state_dict order], "sha256": hex digest of the weights,
       "optimizer": null or {"names": [...], "step": ..}, "info": {free text: model card data}}

- ``w/<name>``: each parameter (float32), shapes exactly ``spec.param_shapes(model)``;
- ``opt/<k>/exp_avg``, ``opt/<k>/exp_avg_sq`` (training checkpoints only): the Adam state of
  parameter k, so that training resumes where it stopped.

The shipped policy and the training checkpoints are the same format; a shipped file just
has no ``opt/`` arrays. Files are written atomically (temporary file, then rename).
``load_checkpoint`` refuses a missing, truncated, corrupt (checksum), foreign, newer or
mismatched file with ONE ``InputError`` line naming the file and the problem.
"""

from __future__ import annotations

import hashlib
import json
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..core.atomic import replacing
from ..core.errors import InputError
from ..core.files import open_regular
from .spec import ModelConfig, param_shapes

FORMAT = "hetuav-policy"
VERSION = 1


@dataclass
class Checkpoint:
    model: ModelConfig
    weights: dict[str, np.ndarray]
    """name -> float32 array, in ``param_shapes`` order."""
    train: dict[str, Any] | None = None
    state: dict[str, Any] = field(default_factory=dict)
    optimizer: dict[str, Any] | None = None
    """{"step": int, "exp_avg": [arrays], "exp_avg_sq": [arrays]} in parameter order, or None."""
    info: dict[str, Any] = field(default_factory=dict)


def _digest(names: list[str], weights: dict[str, np.ndarray]) -> str:
    h = hashlib.sha256()
    for k in names:
        a = np.ascontiguousarray(weights[k], dtype=np.float32)
        h.update(k.encode())
        h.update(str(a.shape).encode())
        h.update(a.tobytes())
    return h.hexdigest()


def save_checkpoint(path: str | Path, ckpt: Checkpoint) -> Path:
    """Write ``ckpt`` to ``path`` atomically; return the path."""
    path = Path(path)
    shapes = param_shapes(ckpt.model)
    names = list(shapes)
    missing = [k for k in names if k not in ckpt.weights]
    if missing or len(ckpt.weights) != len(names):
        raise InputError("weights", sorted(set(ckpt.weights) ^ set(names))[:3],
                         "weights do not match the model configuration", str(path))
    arrays: dict[str, np.ndarray] = {}
    for k in names:
        a = np.asarray(ckpt.weights[k], dtype=np.float32)
        if a.shape != shapes[k]:
            raise InputError(f"weights[{k}]", a.shape, f"expected shape {shapes[k]}", str(path))
        arrays[f"w/{k}"] = a
    opt_meta = None
    if ckpt.optimizer is not None:
        opt_meta = {"step": int(ckpt.optimizer["step"])}
        for i, (m, v) in enumerate(zip(ckpt.optimizer["exp_avg"], ckpt.optimizer["exp_avg_sq"])):
            arrays[f"opt/{i}/exp_avg"] = np.asarray(m, dtype=np.float32)
            arrays[f"opt/{i}/exp_avg_sq"] = np.asarray(v, dtype=np.float32)
        opt_meta["count"] = len(ckpt.optimizer["exp_avg"])
    meta = {"format": FORMAT, "version": VERSION, "model": ckpt.model.to_dict(), "train": ckpt.train,
            "state": ckpt.state, "params": names, "sha256": _digest(names, ckpt.weights),
            "optimizer": opt_meta, "info": ckpt.info}
    arrays["__meta__"] = np.frombuffer(json.dumps(meta, sort_keys=True).encode(), dtype=np.uint8)
    with replacing(path, suffix=".tmp") as tmp:
        with open(tmp, "wb") as f:
            np.savez(f, **arrays)
    return path


def load_checkpoint(path: str | Path) -> Checkpoint:
    """Read and check a policy file. Any problem: ``InputError`` naming ``path`` and the problem."""
    path = Path(path)
    src = str(path)

    def bad(fld: str, value: Any, reason: str) -> InputError:
        return InputError(fld, value, reason, src)

    try:
        with open_regular(path, "policy", field="policy file") as f, np.load(f, allow_pickle=False) as z:
            members = set(z.files)
            if "__meta__" not in members:
                raise bad("__meta__", None, f"not a {FORMAT} file (no metadata record)")
            try:
                meta = json.loads(bytes(z["__meta__"]).decode())
            except (UnicodeDecodeError, json.JSONDecodeError) as e:
                raise bad("__meta__", None, f"corrupt metadata ({e.__class__.__name__})") from None
            if not isinstance(meta, dict) or meta.get("format") != FORMAT:
                raise bad("format", meta.get("format") if isinstance(meta, dict) else meta, f"expected {FORMAT!r}")
            version = meta.get("version")
            if not isinstance(version, int) or version > VERSION or version < 1:
                raise bad("version", version, f"this code reads {FORMAT} versions 1..{VERSION}")
            try:
                model = ModelConfig.from_dict(meta.get("model") or {})
            except (InputError, TypeError) as e:
                raise bad("model", meta.get("model"), f"bad model configuration: {e}") from None
            shapes = param_shapes(model)
            names = meta.get("params")
            if names != list(shapes):
                extra = sorted(set(names or []) - set(shapes))
                lacking = sorted(set(shapes) - set(names or []))
                raise bad("params", (extra or lacking)[:3], "parameter names do not match the model configuration "
                          f"({len(lacking)} missing, {len(extra)} unexpected)")
            weights: dict[str, np.ndarray] = {}
            for k in names:
                key = f"w/{k}"
                if key not in members:
                    raise bad(key, None, "weight missing from the file")
                a = z[key]
                if a.shape != shapes[k]:
                    raise bad(key, a.shape, f"expected shape {shapes[k]} for this model configuration")
                if a.dtype != np.float32:
                    raise bad(key, str(a.dtype), "expected float32")
                weights[k] = a
            if _digest(names, weights) != meta.get("sha256"):
                raise bad("sha256", meta.get("sha256"), "weights do not match their checksum (corrupt file)")
            if not all(np.isfinite(a).all() for a in weights.values()):
                raise bad("weights", None, "weights hold NaN or infinity")
            optimizer = None
            om = meta.get("optimizer")
            if om is not None:
                cnt = int(om["count"])
                try:
                    optimizer = {"step": int(om["step"]),
                                 "exp_avg": [z[f"opt/{i}/exp_avg"] for i in range(cnt)],
                                 "exp_avg_sq": [z[f"opt/{i}/exp_avg_sq"] for i in range(cnt)]}
                except KeyError as e:
                    raise bad("optimizer", str(e), "optimizer state incomplete") from None
    except InputError:
        raise
    except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError, zipfile.LargeZipFile) as e:
        raise bad("policy file", path.name, f"unreadable: truncated or corrupt ({e.__class__.__name__}: {e})") from None
    return Checkpoint(model=model, weights=weights, train=meta.get("train"), state=meta.get("state") or {},
                      optimizer=optimizer, info=meta.get("info") or {})
