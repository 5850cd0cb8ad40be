"""The one bounded reader: every file hetuav reads (instances, schedules, policies, training
datasets, configs, results) comes in through here.

- Regular files only: a FIFO, a device (``/dev/zero``), a socket or a folder is refused
  before anything is read (opened non-blocking, so a FIFO with no writer cannot hang the
  open, then checked with ``fstat`` on the open descriptor: no check-then-open race).
  A symlink is followed; what it points to must be a regular file.
- A size cap per kind of file (``MAX_BYTES``); at most cap + 1 bytes are ever read, so a
  file that grows while it is read is refused too.
- JSON nested deeper than ``MAX_JSON_DEPTH`` is refused with one line, never a
  ``RecursionError`` from the parser or from a checker that walks the value.

Every refusal is an ``InputError`` (or the caller's subclass of it, ``error=``) naming the
file and the reason: the command line prints it as one line and exits 2.
"""

from __future__ import annotations

import io
import json
import os
import stat
from typing import Any, BinaryIO

from .errors import InputError

MiB = 1 << 20
MAX_BYTES = {
    "instance": 64 * MiB,    # S4 (50 UAVs, 100 tasks) is ~60 kB; a 10^4-task instance is a few MB
    "schedule": 256 * MiB,   # a schedule of 10^6 events
    "policy": 1024 * MiB,    # a policy / training checkpoint (.npz of weights and optimiser state)
    "dataset": 4096 * MiB,   # a training or imitation dataset
    "config": 16 * MiB,      # a parameters file (--params-file), a sweep file
    "results": 1024 * MiB,   # a results CSV of a sweep
    "cache": 64 * MiB,       # a planner's cached plan
}
"""The size cap of each kind of file, in bytes."""

MAX_JSON_DEPTH = 200
"""Deepest nesting of JSON arrays and objects a file may have (instances use 4)."""

_KINDS = {stat.S_IFIFO: "a FIFO (named pipe)", stat.S_IFCHR: "a character device", stat.S_IFBLK: "a block device",
          stat.S_IFSOCK: "a socket", stat.S_IFDIR: "a folder"}


def not_regular(mode: int) -> str:
    """What a file of this ``st_mode`` is, for a refusal: "a FIFO (named pipe)", "a folder"..."""
    return _KINDS.get(stat.S_IFMT(mode), "not a regular file")


def _refuse(error: type[InputError], path: str, reason: str, field: str) -> InputError:
    return error(field, path, reason, path)


def open_regular(path: str | os.PathLike, kind: str, *, error: type[InputError] = InputError,
                 field: str = "$") -> BinaryIO:
    """Open ``path`` for reading in binary if it is a regular file within the cap of ``kind``."""
    cap = MAX_BYTES[kind]
    src = os.fspath(path)
    try:
        fd = os.open(src, os.O_RDONLY | os.O_NONBLOCK | getattr(os, "O_CLOEXEC", 0))
    except FileNotFoundError:
        raise _refuse(error, src, "cannot read: no such file", field) from None
    except OSError as e:
        raise _refuse(error, src, f"cannot read: {e.strerror or e}", field) from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            raise _refuse(error, src, f"{not_regular(st.st_mode)}, not a regular file: refused", field)
        if st.st_size > cap:
            raise _refuse(error, src, f"{st.st_size} bytes: larger than the {cap // MiB} MiB a {kind} file may have",
                          field)
        os.set_blocking(fd, True)
        return os.fdopen(fd, "rb")
    except BaseException:
        os.close(fd)
        raise


def read_bytes(path: str | os.PathLike, kind: str, *, error: type[InputError] = InputError, field: str = "$") -> bytes:
    """The whole content of a regular file within the cap of ``kind``."""
    cap = MAX_BYTES[kind]
    src = os.fspath(path)
    with open_regular(src, kind, error=error, field=field) as f:
        try:
            data = f.read(cap + 1)
        except OSError as e:
            raise _refuse(error, src, f"cannot read: {e.strerror or e}", field) from None
    if len(data) > cap:
        raise _refuse(error, src, f"grew past the {cap // MiB} MiB a {kind} file may have while read", field)
    return data


def read_text(path: str | os.PathLike, kind: str, *, error: type[InputError] = InputError, field: str = "$") -> str:
    """``read_bytes`` decoded as UTF-8 (a file that is not UTF-8 is refused, with where)."""
    data = read_bytes(path, kind, error=error, field=field)
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as e:
        raise error(field, data[max(0, e.start - 10): e.start + 10], f"not UTF-8 text: {e.reason}",
                    os.fspath(path)) from None


def open_text(path: str | os.PathLike, kind: str, *, error: type[InputError] = InputError,
              field: str = "$") -> io.TextIOWrapper:
    """A text stream (UTF-8, universal newlines off: for ``csv``) over a checked regular file."""
    return io.TextIOWrapper(open_regular(path, kind, error=error, field=field), encoding="utf-8", newline="")


def json_depth(value: Any) -> int:
    """Nesting depth of a parsed JSON value (0 for a scalar), without recursion."""
    depth, stack = 0, [(value, 1)]
    while stack:
        x, d = stack.pop()
        if isinstance(x, dict):
            x = x.values()
        elif not isinstance(x, list):
            continue
        depth = max(depth, d)
        stack.extend((v, d + 1) for v in x if isinstance(v, (dict, list)))
    return depth


def loads_json(text: str | bytes, source: str, *, error: type[InputError] = InputError, **loads_kw) -> Any:
    """``json.loads`` with the depth bound; a syntax error names line and column."""
    try:
        value = json.loads(text, **loads_kw)
    except RecursionError:
        raise error("$", source, f"JSON nested deeper than {MAX_JSON_DEPTH} levels: refused", source) from None
    except json.JSONDecodeError as e:
        raise error(f"line {e.lineno} column {e.colno}", e.doc[max(0, e.pos - 10): e.pos + 10],
                    f"not JSON: {e.msg}", source) from None
    if json_depth(value) > MAX_JSON_DEPTH:
        raise error("$", source, f"JSON nested deeper than {MAX_JSON_DEPTH} levels: refused", source)
    return value


def read_json(path: str | os.PathLike, kind: str, *, error: type[InputError] = InputError, **loads_kw) -> Any:
    """A regular file within the cap of ``kind``, UTF-8, parsed as JSON within the depth bound."""
    return loads_json(read_text(path, kind, error=error), os.fspath(path), error=error, **loads_kw)
