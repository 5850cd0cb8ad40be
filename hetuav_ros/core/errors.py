"""Errors raised on bad input. Each names the field and the value it refused."""

from __future__ import annotations


def printable(text: object, limit: int = 200) -> str:
    """Text read from a file or a message, safe to print: control characters escaped
    (``\\x1b``, ``\\n``), at most ``limit`` characters (``...`` marks a cut)."""
    s = "".join(c if c.isprintable() else c.encode("unicode_escape").decode("ascii") for c in str(text))
    return s if len(s) <= limit else s[:limit - 3] + "..."


class HetuavError(Exception):
    """Base class for every error the project raises on purpose."""


class InputError(HetuavError, ValueError):
    """Bad input: names where (file or message), which field, which value, and why.

    ``str(err)`` is one line: ``<source>: <field> = <value>: <reason>``.
    """

    def __init__(self, field: str, value: object, reason: str, source: str | None = None):
        self.field = field
        self.value = value
        self.reason = reason
        self.source = source
        super().__init__(self._line())

    def _line(self) -> str:
        shown = repr(self.value)
        if len(shown) > 80:  # keep both ends: a path's file name is at its end
            shown = shown[:45] + "..." + shown[-32:]
        head = f"{self.source}: " if self.source else ""
        return f"{head}{self.field} = {shown}: {self.reason}"

    def with_source(self, source: str) -> "InputError":
        """The same error, attributed to a file or message."""
        return type(self)(self.field, self.value, self.reason, source)


class InstanceError(InputError):
    """An instance (file or object) breaks a rule of the problem model."""


class ScheduleError(InputError):
    """A schedule file is malformed (not: infeasible; see ``validate``)."""
