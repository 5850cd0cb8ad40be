"""Recording files: ``merge_recordings`` (the parts into one file) and ``verify_recording``
(check and summarise one), through the ``rerun`` command-line tool and the Python reader."""

from __future__ import annotations

import math
import os
import re
import shutil
import subprocess
from collections import Counter
from pathlib import Path
from typing import Any, Sequence

from ...core.atomic import replacing
from ...core.errors import InputError
from .common import NONE_ID, TIMELINE, VIZ_REQUIREMENTS, RecordingError, _rerun


# ---- files: merge, verify -----------------------------------------------------------------------
def rerun_cli() -> str:
    """Path of the ``rerun`` command-line tool: $RERUN_CLI_PATH, the one shipped in the
    rerun-sdk wheel, or ``rerun`` on PATH."""
    env = os.environ.get("RERUN_CLI_PATH")
    if env:
        return env
    import importlib.util
    spec = importlib.util.find_spec("rerun_cli")
    if spec is not None and spec.origin:
        exe = Path(spec.origin).with_name("rerun")
        if exe.exists():
            return str(exe)
    found = shutil.which("rerun")
    if found:
        return found
    raise RecordingError(f"no rerun command-line tool found: pip install -r {VIZ_REQUIREMENTS}")


def _cli(args: list[str], what: str, timeout: float = 300.0) -> subprocess.CompletedProcess:
    proc = subprocess.run([rerun_cli(), *args], capture_output=True, text=True, timeout=timeout)
    if proc.returncode != 0:
        tail = (proc.stderr or proc.stdout).strip().splitlines()
        detail = "; ".join(line for line in tail[-3:] if line.strip())
        raise RecordingError(f"{what}: rerun {' '.join(args[:2])} exited {proc.returncode}: {detail}")
    return proc


def _stores(path: Path) -> tuple[list, list]:
    """(recording stores, blueprint stores) of an .rrd file (also one without a footer)."""
    import warnings

    from rerun.chunk import RrdReader
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # "no footer": a part whose process was killed; merging fixes it
        try:
            reader = RrdReader(path)
            return reader.recordings(), reader.blueprints()
        except Exception as e:  # the bindings raise several types for unreadable files
            raise RecordingError(f"{path}: not a readable .rrd file: {e}") from None


def merge_recordings(paths: Sequence[str | os.PathLike], out: str | os.PathLike, *, delete_parts: bool = True) -> Path:
    """Merge the parts of one recording (same application id and recording id) into ``out``
    with ``rerun rrd merge``, verify the result, and only then delete the parts (and their
    folder when it is left empty). A part whose process was killed (no footer, even a last
    message cut short, or an empty file) merges: what reached the file is kept.
    On any failure ``out`` is not written and the parts stay."""
    _rerun()
    parts = [Path(p) for p in paths]
    if not parts:
        raise InputError("paths", [], "at least one part to merge")
    out = Path(out)
    for p in parts:
        if not p.is_file():
            raise InputError("part", str(p), "no such file")
        if p.resolve() == out.resolve():
            raise InputError("out", str(out), "is also one of the parts")
    with replacing(out, suffix=".rrd") as tmp_path:
        tmp = str(tmp_path)
        _cli(["rrd", "merge", *map(str, parts), "-o", tmp], f"merging {len(parts)} parts into {out}")
        _cli(["rrd", "verify", tmp], f"verifying the merged {out}")
        recs, _ = _stores(Path(tmp))
        if len(recs) != 1:
            found = sorted((r.application_id, r.recording_id) for r in recs)
            raise RecordingError(f"parts {', '.join(map(str, parts))} belong to {len(recs)} different recordings "
                                 f"(application id, recording id): {found}; give every process the same ids")
    if delete_parts:
        for p in parts:
            p.unlink()
        for folder in {p.parent for p in parts}:
            if folder.name.endswith(".parts") and not any(folder.iterdir()):
                folder.rmdir()
    return out


def _seconds(column) -> list[float]:
    import pyarrow as pa
    return [None if x is None else x / 1e9 for x in column.cast(pa.int64()).to_pylist()]


def verify_recording(path: str | os.PathLike) -> dict[str, Any]:
    """Check a recording with ``rerun rrd verify`` and summarise it with the Python reader.

    Returns ``path``, ``size_bytes``, ``application_id``, ``recording_id``, ``blueprints``
    (count), ``entity_paths`` (sorted, no leading slash), ``uavs`` / ``tasks`` (ids seen under
    world/uav, world/task), ``n_uavs``, ``n_tasks``, ``time_range`` ((first, last) sim_time in
    time units, None if nothing is timed), ``events`` (count), ``events_by_kind``, ``event_list``
    ([(t, kind, uav, task)] in time order), ``uav_states`` / ``task_states`` ({id: [(t, state)]},
    the state lanes), ``decisions`` ({uav: count}), ``instance`` and ``metrics`` (the static values).
    Raises ``RecordingError`` when the file does not verify or holds other than one recording.
    """
    p = Path(path)
    if not p.is_file():
        raise InputError("recording", str(p), "no such file")
    _rerun()
    _cli(["rrd", "verify", str(p)], f"{p}")
    recs, bps = _stores(p)
    if len(recs) != 1:
        raise RecordingError(f"{p}: holds {len(recs)} recordings; a mission recording holds exactly one")
    from rerun.chunk import RrdReader

    entities: set[str] = set()
    t_min, t_max = math.inf, -math.inf
    rows: dict[str, list[tuple]] = {}  # entity -> [(t, row id, record)]
    statics: dict[str, dict[str, Any]] = {}
    for chunk in RrdReader(p).stream(store=recs[0]):
        ent = chunk.entity_path.lstrip("/")
        if ent.startswith("__"):
            continue
        entities.add(ent)
        batch = chunk.to_record_batch()
        cols = batch.schema.names
        if chunk.is_static:
            if ent in ("mission/instance", "mission/metrics"):
                d = statics.setdefault(ent, {})
                for c in cols:
                    if ":" not in c and c != "rerun.controls.RowId":
                        v = batch.column(c).to_pylist()[-1]
                        d[c] = v[0] if isinstance(v, list) and len(v) == 1 else v
            continue
        if TIMELINE not in cols:
            continue
        ts = _seconds(batch.column(TIMELINE))
        valid = [t for t in ts if t is not None]
        if valid:
            t_min, t_max = min(t_min, min(valid)), max(t_max, max(valid))
        if ent == "events" or ent.startswith("schedule/") or re.fullmatch(r"decision/uav/\d+", ent):
            ids = batch.column("rerun.controls.RowId").to_pylist()
            data = {c: batch.column(c).to_pylist() for c in cols
                    if c in ("StateChange:state", "kind", "uav", "task", "action")}
            for i, t in enumerate(ts):
                rec = {c: (v[i][0] if isinstance(v[i], list) and v[i] else None) for c, v in data.items()}
                if any(v is not None for v in rec.values()):
                    rows.setdefault(ent, []).append((t, ids[i], rec))
    for v in rows.values():
        v.sort(key=lambda r: (r[0], r[1]))

    def ids_under(prefix: str) -> list[int]:
        return sorted({int(m.group(1)) for e in entities if (m := re.fullmatch(prefix + r"/(\d+)", e))})

    def lanes(prefix: str) -> dict[int, list[tuple[float, str]]]:
        out = {}
        for e, rs in rows.items():
            m = re.fullmatch(prefix + r"/(\d+)", e)
            if m:
                out[int(m.group(1))] = [(t, r["StateChange:state"]) for t, _, r in rs if r.get("StateChange:state")]
        return dict(sorted(out.items()))

    def opt(x):
        return None if x is None or x == NONE_ID else int(x)

    events = [(t, r["kind"], opt(r.get("uav")), opt(r.get("task")))
              for t, _, r in rows.get("events", []) if r.get("kind")]
    uavs, tasks = ids_under("world/uav"), ids_under("world/task")
    return {
        "path": str(p),
        "size_bytes": p.stat().st_size,
        "application_id": recs[0].application_id,
        "recording_id": recs[0].recording_id,
        "blueprints": len(bps),
        "entity_paths": sorted(entities),
        "uavs": uavs,
        "n_uavs": len(uavs),
        "tasks": tasks,
        "n_tasks": len(tasks),
        "time_range": None if t_min > t_max else (t_min, t_max),
        "events": len(events),
        "events_by_kind": dict(Counter(k for _, k, _, _ in events)),
        "event_list": events,
        "uav_states": lanes("schedule/uav"),
        "task_states": lanes("schedule/task"),
        "decisions": {int(e.rsplit("/", 1)[1]): sum(1 for _, _, r in rs if r.get("kind") == "decision")
                      for e, rs in sorted(rows.items()) if e.startswith("decision/uav/")},
        "instance": statics.get("mission/instance", {}),
        "metrics": statics.get("mission/metrics", {}),
    }
