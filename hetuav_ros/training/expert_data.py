"""The expert-iteration dataset: look-ahead labels on disk, append-only, versioned (torch-free).

A dataset is a folder (``runs/expert/<name>/``)::

    manifest.json        format id, version, the stored frames' input layout, the
                         generations (labelling settings) and the shards, with counts
    shard-000000.npz     labelled missions (numpy's compressed zip, no pickle)
    shard-000001.npz     ...

``manifest.json``::

    {"format": "hetuav-expert-dataset", "version": 1,
     "layout": {"obs_version", "d_max", "dim_max", "window", "time_scale"},  # of the stored frames
     "generations": [{"id": 0, "settings": {planner spec, policy sha256, ...}}, ...],
     "shards": [{"file", "sha256", "generation", "episodes": [[scenario, fleet, seed], ...],
                 "decisions", "searched", "bytes"}, ...],
     "counts": {"episodes", "decisions", "searched"}}

A generation is one set of labelling settings (``LabelSettings.to_dict``: the planner spec,
the prior policy's weight digest, the simulator's rules, the generator version). The
labeller appends to the generation whose settings equal its own, or opens a new one (the
next round of expert iteration: labels from the improved policy). A mission (scenario,
fleet, seed) stored in any generation is never labelled again (``done_seeds``): each round
labels new instances.

A shard holds whole missions, decisions in the order they were taken (``SHARD_ARRAYS``):
per mission ``ep_*``, per decision the network input of ``policy/features.py`` (task and
UAV rows, ragged: ``task_off``/``uav_off`` index the rows of decision k), the UAV and its
decision index, the search's candidates with their play-out costs (ragged: ``cand_off``),
its choice, the base policy's action, the prior's probabilities and the CCT rollbacks
credited to the decision. The LSTM state is not stored: a UAV's decisions of a mission are
its whole sequence (4-40 decisions), which the trainer re-runs from the zero state, so the
state is exact for any weights (a stored state would be the labelling policy's).

Writes are atomic (``core/atomic.replacing``): a shard is complete or absent, the manifest
is replaced after the shard is in place. A crash between the two leaves a shard the
manifest does not list: ``open_dataset`` removes it (and any temporary file), so its
missions are labelled again. Reads go through the bounded reader (``core/files``, kind
``dataset``) and check each shard's SHA-256 against the manifest; every problem is one
``InputError`` line naming the file and the field.
"""

from __future__ import annotations

import hashlib
import io
import json
import os
import re
import zipfile
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Iterable

import numpy as np

from ..core.atomic import replacing, write_text_atomic
from ..core.errors import InputError
from ..core.files import read_bytes, read_json

FORMAT = "hetuav-expert-dataset"
VERSION = 1
MANIFEST = "manifest.json"
SHARD_RE = re.compile(r"^shard-(\d{6})\.npz$")

SHARD_ARRAYS: dict[str, tuple[str, str]] = {
    # name: (dtype kind, length: E missions, M decisions, R task rows, Q UAV rows, C candidates, +1 offsets)
    "ep_scenario": ("U", "E"), "ep_fleet": ("U", "E"), "ep_seed": ("i", "E"), "ep_reward": ("f", "E"),
    "ep_makespan": ("f", "E"), "ep_first": ("i", "E"), "ep_decisions": ("i", "E"),
    "uav": ("i", "M"), "step": ("i", "M"), "me": ("i", "M"), "action": ("i", "M"), "base_action": ("i", "M"),
    "rollbacks": ("i", "M"),
    "task_off": ("i", "M+1"), "tasks": ("f", "R"), "task_valid": ("b", "R"), "legal": ("b", "R"),
    "prior": ("f", "R"),
    "uav_off": ("i", "M+1"), "uavs": ("f", "Q"), "uav_valid": ("b", "Q"),
    "cand_off": ("i", "M+1"), "cand_action": ("i", "C"), "cand_cost": ("f", "C"), "cand_finish": ("f", "C"),
}
"""Every array of a shard: dtype kind and length (the module docstring says what each is)."""


@dataclass
class MissionLabels:
    """One labelled mission (what ``expert_label.label_mission`` returns): per-decision lists."""

    scenario: str
    fleet: str
    seed: int
    reward: float = 0.0
    """R = -T - W (Equation 2) of the mission the look-ahead flew."""
    makespan: float = 0.0
    uav: list[int] = field(default_factory=list)
    step: list[int] = field(default_factory=list)
    me: list[int] = field(default_factory=list)
    action: list[int] = field(default_factory=list)
    base_action: list[int] = field(default_factory=list)
    rollbacks: list[int] = field(default_factory=list)
    tasks: list[np.ndarray] = field(default_factory=list)
    task_valid: list[np.ndarray] = field(default_factory=list)
    legal: list[np.ndarray] = field(default_factory=list)
    prior: list[np.ndarray] = field(default_factory=list)
    uavs: list[np.ndarray] = field(default_factory=list)
    uav_valid: list[np.ndarray] = field(default_factory=list)
    cand_action: list[tuple[int, ...]] = field(default_factory=list)
    cand_cost: list[tuple[float, ...]] = field(default_factory=list)
    cand_finish: list[tuple[float, ...]] = field(default_factory=list)

    @property
    def decisions(self) -> int:
        return len(self.action)

    @property
    def searched(self) -> int:
        """Decisions with at least two candidates played out (a real choice)."""
        return sum(len(c) > 1 for c in self.cand_action)


def _offsets(parts: list) -> np.ndarray:
    return np.concatenate([[0], np.cumsum([len(x) for x in parts])]).astype(np.int64)


def shard_arrays(missions: list[MissionLabels]) -> dict[str, np.ndarray]:
    """The arrays of one shard holding ``missions`` (``SHARD_ARRAYS``)."""
    cat = lambda key: [x for m in missions for x in getattr(m, key)]  # noqa: E731
    counts = [m.decisions for m in missions]
    tasks, uavs, cands = cat("tasks"), cat("uavs"), cat("cand_action")
    return {
        "ep_scenario": np.array([m.scenario for m in missions], dtype=str),
        "ep_fleet": np.array([m.fleet for m in missions], dtype=str),
        "ep_seed": np.array([m.seed for m in missions], dtype=np.int64),
        "ep_reward": np.array([m.reward for m in missions], dtype=np.float64),
        "ep_makespan": np.array([m.makespan for m in missions], dtype=np.float64),
        "ep_first": np.concatenate([[0], np.cumsum(counts)[:-1]]).astype(np.int64),
        "ep_decisions": np.array(counts, dtype=np.int64),
        **{k: np.array(cat(k), dtype=np.int16) for k in ("uav", "step", "me", "action", "base_action", "rollbacks")},
        "task_off": _offsets(tasks), "tasks": np.concatenate(tasks).astype(np.float32),
        "task_valid": np.concatenate(cat("task_valid")).astype(bool),
        "legal": np.concatenate(cat("legal")).astype(bool),
        "prior": np.concatenate(cat("prior")).astype(np.float32),
        "uav_off": _offsets(uavs), "uavs": np.concatenate(uavs).astype(np.float32),
        "uav_valid": np.concatenate(cat("uav_valid")).astype(bool),
        "cand_off": _offsets(cands),
        "cand_action": np.array([a for c in cands for a in c], dtype=np.int16),
        "cand_cost": np.array([a for c in cat("cand_cost") for a in c], dtype=np.float64),
        "cand_finish": np.array([a for c in cat("cand_finish") for a in c], dtype=np.float64),
    }


def check_shard(z: dict[str, np.ndarray], src: str) -> None:
    """Every array present, of its dtype kind and length, offsets consistent; else one line."""
    for name, (kind, _) in SHARD_ARRAYS.items():
        if name not in z:
            raise InputError(name, None, "array missing from the shard", src)
        if z[name].dtype.kind != kind:
            raise InputError(name, str(z[name].dtype), f"expected dtype kind {kind!r}", src)
    E, M = len(z["ep_seed"]), len(z["uav"])
    sizes = {"E": E, "M": M, "M+1": M + 1, "R": len(z["tasks"]), "Q": len(z["uavs"]), "C": len(z["cand_action"])}
    for name, (_, length) in SHARD_ARRAYS.items():
        if len(z[name]) != sizes[length]:
            raise InputError(name, len(z[name]), f"expected length {length} = {sizes[length]}", src)
    for off, rows in (("task_off", "R"), ("uav_off", "Q"), ("cand_off", "C")):
        o = z[off]
        if o[0] != 0 or o[-1] != sizes[rows] or (np.diff(o) < 0).any():
            raise InputError(off, o[-1], f"offsets must rise from 0 to {rows} = {sizes[rows]}", src)
    if int(z["ep_decisions"].sum()) != M:
        raise InputError("ep_decisions", int(z["ep_decisions"].sum()), f"must add up to the {M} decisions", src)
    for name in ("tasks", "uavs", "prior", "cand_cost", "ep_reward"):
        if not np.isfinite(z[name]).all():
            raise InputError(name, None, "holds NaN or infinity", src)


@dataclass
class Dataset:
    """An opened dataset folder: its manifest (``open_dataset``)."""

    root: Path
    manifest: dict[str, Any]

    @property
    def shards(self) -> list[dict[str, Any]]:
        return self.manifest["shards"]

    def done_seeds(self) -> set[tuple[str, str, int]]:
        """(scenario, fleet, seed) of every mission stored, in any generation."""
        return {(s, f, int(k)) for sh in self.shards for s, f, k in sh["episodes"]}

    def generation(self, settings: dict[str, Any]) -> int:
        """The id of the generation with these settings (added to the manifest if new; saved
        with the next shard)."""
        for g in self.manifest["generations"]:
            if g["settings"] == settings:
                return int(g["id"])
        gid = len(self.manifest["generations"])
        self.manifest["generations"].append({"id": gid, "settings": settings})
        return gid

    def append(self, missions: list[MissionLabels], generation: int) -> Path:
        """Write ``missions`` as the next shard (atomically), then the manifest; the shard's path."""
        taken = [int(SHARD_RE.match(sh["file"]).group(1)) for sh in self.shards]
        path = self.root / f"shard-{(max(taken) + 1 if taken else 0):06d}.npz"
        buf = io.BytesIO()
        np.savez_compressed(buf, **shard_arrays(missions))
        data = buf.getvalue()
        with replacing(path, suffix=".tmp") as tmp:
            tmp.write_bytes(data)
        self.shards.append({"file": path.name, "sha256": hashlib.sha256(data).hexdigest(), "generation": generation,
                            "episodes": [[m.scenario, m.fleet, int(m.seed)] for m in missions],
                            "decisions": sum(m.decisions for m in missions),
                            "searched": sum(m.searched for m in missions), "bytes": len(data)})
        c = self.manifest["counts"]
        c["episodes"] += len(missions)
        c["decisions"] += sum(m.decisions for m in missions)
        c["searched"] += sum(m.searched for m in missions)
        self.save()
        return path

    def save(self) -> None:
        write_text_atomic(self.root / MANIFEST, json.dumps(self.manifest, indent=1) + "\n")

    def read_shard(self, entry: dict[str, Any]) -> dict[str, np.ndarray]:
        """The arrays of one listed shard, checked (digest, arrays, lengths)."""
        path = self.root / entry["file"]
        src = str(path)
        data = read_bytes(path, "dataset", field="shard")
        if hashlib.sha256(data).hexdigest() != entry["sha256"]:
            raise InputError("sha256", entry["sha256"], "the shard does not match the manifest's digest (corrupt "
                                                        "or replaced file)", src)
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as z:
                arrays = {k: z[k] for k in z.files}
        except (zipfile.BadZipFile, EOFError, OSError, ValueError, KeyError) as e:
            raise InputError("shard", path.name, f"unreadable: {e.__class__.__name__}: {e}", src) from None
        check_shard(arrays, src)
        return arrays

    def read(self, generations: Iterable[int] | None = None) -> list[dict[str, np.ndarray]]:
        """Every shard's arrays (of the given generations, default all), in manifest order."""
        keep = None if generations is None else set(generations)
        return [self.read_shard(sh) for sh in self.shards if keep is None or sh["generation"] in keep]


def new_manifest(layout: dict[str, Any]) -> dict[str, Any]:
    return {"format": FORMAT, "version": VERSION, "layout": layout, "generations": [], "shards": [],
            "counts": {"episodes": 0, "decisions": 0, "searched": 0}}


def _check_manifest(m: Any, src: str) -> dict[str, Any]:
    if not isinstance(m, dict) or m.get("format") != FORMAT:
        raise InputError("format", m.get("format") if isinstance(m, dict) else m, f"expected {FORMAT!r}", src)
    if m.get("version") != VERSION:
        raise InputError("version", m.get("version"), f"this code reads {FORMAT} version {VERSION}", src)
    for key, typ in (("layout", dict), ("generations", list), ("shards", list), ("counts", dict)):
        if not isinstance(m.get(key), typ):
            raise InputError(key, m.get(key), f"expected a JSON {typ.__name__}", src)
    gens = {g.get("id") for g in m["generations"] if isinstance(g, dict)}
    for k, sh in enumerate(m["shards"]):
        if not isinstance(sh, dict) or not SHARD_RE.match(str(sh.get("file", ""))):
            raise InputError(f"shards[{k}].file", sh.get("file") if isinstance(sh, dict) else sh,
                             "expected shard-NNNNNN.npz", src)
        if sh.get("generation") not in gens:
            raise InputError(f"shards[{k}].generation", sh.get("generation"), "no such generation", src)
        for key in ("sha256", "episodes", "decisions"):
            if key not in sh:
                raise InputError(f"shards[{k}].{key}", None, "missing", src)
    return m


def open_dataset(root: str | Path, layout: dict[str, Any] | None = None, create: bool = False,
                 tidy: bool = True) -> Dataset:
    """Open the dataset at ``root`` (``create``: make it if absent, with frames in ``layout``).
    ``tidy``: remove shards the manifest does not list and temporary files (a crash's
    leftovers), saying so on stderr. A ``layout`` that differs from the stored one is refused."""
    root = Path(root)
    mpath = root / MANIFEST
    if not mpath.exists():
        if not create:
            raise InputError("dataset", str(root), f"no {MANIFEST}: not an expert dataset (label one first)")
        if layout is None:
            raise InputError("layout", None, "a new dataset needs the frames' input layout")
        root.mkdir(parents=True, exist_ok=True)
        ds = Dataset(root, new_manifest(layout))
        ds.save()
    else:
        ds = Dataset(root, _check_manifest(read_json(mpath, "dataset"), str(mpath)))
        if layout is not None and ds.manifest["layout"] != layout:
            raise InputError("layout", ds.manifest["layout"], f"the dataset's frames are in another input layout "
                                                              f"than {layout}: label into a new dataset", str(mpath))
    if tidy:
        listed = {sh["file"] for sh in ds.shards}
        for p in sorted(root.iterdir()):
            stray = (SHARD_RE.match(p.name) and p.name not in listed) or p.name.startswith((".shard-", f".{MANIFEST}."))
            if stray and p.is_file():
                import sys
                print(f"expert dataset {root}: removing {p.name} (not in the manifest: an interrupted write)",
                      file=sys.stderr)
                os.unlink(p)
    return ds
