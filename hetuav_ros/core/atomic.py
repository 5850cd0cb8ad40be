"""All-or-nothing file writes: every file hetuav writes (schedules, results, charts,
recordings, policies) goes through ``replacing``, so a crash or an error never leaves a
half-written file where a good one (or none) was.
"""

from __future__ import annotations

import os
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Iterator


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
    left as it was. ``suffix``: for writers that look at the extension (``.rrd``)."""
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=suffix, dir=target.parent)
    os.close(fd)
    try:
        yield Path(tmp)
        os.chmod(tmp, file_mode())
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
