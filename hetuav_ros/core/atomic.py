"""All-or-nothing file writes: every file hetuav writes (schedules, results, charts,
recordings, policies) goes through ``replacing``, so a crash or an error never leaves a
half-written file where a good one (or none) was.
"""

from __future__ import annotations

import os
import stat
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator

from .errors import InputError
from .files import not_regular


def file_mode() -> int:
    """The mode an ordinary new file gets under the current umask (0666 & ~umask)."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


@contextmanager
def replacing(path: str | os.PathLike, suffix: str = "") -> Iterator[Path]:
    """Yield a temporary path next to ``path`` (same folder: the rename is atomic) for the
    caller to write; when the block ends normally the file gets the usual mode (not
    mkstemp's 0600) and replaces ``path``; on any exception it is removed and ``path`` is
    left as it was. ``suffix``: for writers that look at the extension (``.rrd``).

    An existing file keeps its mode. A symlink is followed: the file it points to is
    replaced, the link stays. An existing FIFO, device, socket or folder is refused
    (``InputError``), before anything is written."""
    target = Path(os.path.realpath(path))
    mode = file_mode()
    try:
        st = os.stat(target)
    except FileNotFoundError:
        pass
    else:
        if not stat.S_ISREG(st.st_mode):
            raise InputError("output", os.fspath(path), f"{not_regular(st.st_mode)}, not a regular file: refused",
                             os.fspath(path))
        mode = stat.S_IMODE(st.st_mode)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, mode)
        os.replace(tmp, target)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text_atomic(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` exactly (no newline added, none translated) all or nothing."""
    with replacing(path) as tmp:
        with open(tmp, "w", newline="") as f:
            f.write(text)


def check_output(path: str | os.PathLike, option: str, inputs=()) -> None:
    """Refuse, before any work, an output path that is one of the command's ``inputs``
    (the same file, also through a symlink or a hard link), or an existing FIFO, device,
    socket or folder. ``InputError`` naming the option; the command line exits 2."""
    p = os.fspath(path)
    try:
        st = os.stat(p)
    except FileNotFoundError:
        return
    except OSError as e:
        raise InputError(option, p, f"cannot be written: {e.strerror or e}") from None
    if not stat.S_ISREG(st.st_mode):
        raise InputError(option, p, f"{not_regular(st.st_mode)}: an output must be a regular file (or a new one)")
    for inp in inputs:
        if inp is None:
            continue
        try:
            same = os.path.samefile(p, inp)
        except OSError:
            continue
        if same:
            raise InputError(option, p, f"is the input {os.fspath(inp)!r} of this command: it would be overwritten")
