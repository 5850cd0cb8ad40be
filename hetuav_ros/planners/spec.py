"""The planner spec: one line of text naming a planner and its options, accepted everywhere.

``hetuav simulate --planner``, ``hetuav bench --planners``, ``scripts/launch_swarm.py
--planner``, the trainer's ``--bc-teacher`` and the ``planner`` parameter of the ROS 2 and
Zenoh nodes all take a spec and read it with ``parse_spec``. Syntax::

    SPEC    = NAME [":" OPTIONS] [":" SPEC]
    OPTIONS = KEY "=" VALUE {"," KEY "=" VALUE}

- Tokens are separated by ``:``. A token that contains ``=`` is an option list; one
  without is a name.
- **An option list belongs to the name right before it**, and a name has at most one.
- A name followed by another name is a wrapper around the spec that follows:
  ``online:ga:n_gen=10,pop_size=50`` is the ``online`` wrapper around ``ga`` with options
  ``n_gen=10, pop_size=50``. A wrapper's own options come right after the wrapper's name,
  before the spec it wraps: ``online:cache=runs/plans:ga:n_gen=10`` (``online`` with
  ``cache=runs/plans``, around ``ga`` with ``n_gen=10``).
- A value is JSON when it parses as JSON (``10``, ``0.5``, ``true``, ``"x"``,
  ``[1,2,1]``, ``{"a":1}``), else the bare string (``path=policies/x.npz``). Commas and
  colons inside brackets, braces or double quotes belong to the value
  (``weights=[1,2,1],seed=3``); a value that starts with ``[``, ``{`` or ``"`` must be
  valid JSON.

``format_spec`` writes the canonical text (keys sorted, values compact), which
``parse_spec`` reads back to an equal spec. ``planner_from_spec`` builds the planner.
A bad spec is an ``InputError`` (one line) whose field is the offending key, or
``planner`` when no key is to blame.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field, replace
from typing import Any

from ..core.errors import InputError
from .base import OfflinePlanner, OnlinePlanner, get_planner
from .follow import PlanTeacher

FIELD = "planner"
_NAME = re.compile(r"[A-Za-z_][A-Za-z0-9_.\-]*\Z")
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]*\Z")
_OPEN, _CLOSE = "[{", "]}"
_PLAIN_UNSAFE = set(":,\"[]{}") | {" ", "\t", "\n"}


@dataclass(frozen=True)
class PlannerSpec:
    """A parsed spec: ``name`` with ``options``; for a wrapper, the spec it wraps (``inner``)."""

    name: str
    options: dict[str, Any] = field(default_factory=dict)
    inner: PlannerSpec | None = None

    def __str__(self) -> str:
        return format_spec(self)

    @property
    def names(self) -> str:
        """The names alone, outermost first: ``online:ga`` for ``online:cache=d:ga:n_gen=5``."""
        return self.name if self.inner is None else f"{self.name}:{self.inner.names}"

    @property
    def innermost(self) -> PlannerSpec:
        return self if self.inner is None else self.inner.innermost

    def with_innermost_options(self, options: dict[str, Any]) -> PlannerSpec:
        """This spec with ``options`` added to its innermost planner's options."""
        if self.inner is None:
            return replace(self, options={**self.options, **options})
        return replace(self, inner=self.inner.with_innermost_options(options))


# ---- parsing ------------------------------------------------------------------------------
def _split(text: str, sep: str, whole: str) -> list[str]:
    """``text`` cut at each ``sep`` outside brackets, braces and double quotes. An unbalanced
    bracket or quote is an ``InputError`` naming the key whose value it is in."""
    parts, depth, start, i = [], [], 0, 0
    quote = False
    while i < len(text):
        ch = text[i]
        if quote:
            if ch == "\\":
                i += 1
            elif ch == '"':
                quote = False
        elif ch == '"':
            quote = True
            where = i
        elif ch in _OPEN:
            depth.append((ch, i))
        elif ch in _CLOSE:
            if not depth or _OPEN[_CLOSE.index(ch)] != depth[-1][0]:
                raise _unbalanced(text, depth[0][1] if depth else i, f"{ch!r} does not close a bracket", whole)
            depth.pop()
        elif ch == sep and not depth:
            parts.append(text[start:i])
            start = i + 1
        i += 1
    if depth:
        raise _unbalanced(text, depth[0][1], f"{depth[0][0]!r} without its closing bracket", whole)
    if quote:
        raise _unbalanced(text, where, "a double quote without its closing quote", whole)
    parts.append(text[start:])
    return parts


def _unbalanced(text: str, pos: int, what: str, whole: str) -> InputError:
    head = re.split(r"[:,]", text[:pos])[-1]
    key, eq, _ = head.partition("=")
    if eq and _KEY.match(key.strip()):
        return InputError(key.strip(), text[pos - len(head) + len(key) + 1:], f"{what} in this value (spec {whole!r})")
    return InputError(FIELD, whole, f"{what} at character {pos + 1}")


def _value(key: str, raw: str) -> Any:
    if raw.strip() == "":
        raise InputError(key, raw, 'an option needs a value: KEY=VALUE (an empty string is "")')
    try:
        return json.loads(raw)
    except ValueError:
        if raw.lstrip()[:1] in ('"', "[", "{"):
            raise InputError(key, raw, "not valid JSON (a value that starts with a bracket or a quote is JSON)") from None
        return raw


def _options(token: str, whole: str) -> dict[str, Any]:
    options: dict[str, Any] = {}
    for item in _split(token, ",", whole):
        key, eq, raw = item.partition("=")
        key = key.strip()
        if not eq:
            raise InputError(FIELD, whole, f"{item!r} in an option list: expected KEY=VALUE")
        if not key:
            raise InputError(FIELD, whole, f"{item!r}: an option needs a key: KEY=VALUE, e.g. n_gen=10")
        if not _KEY.match(key):
            raise InputError(key, raw, "not an option key (letters, digits and _)")
        if key in options:
            raise InputError(key, raw, f"given twice in {whole!r}")
        options[key] = _value(key, raw)
    return options


def parse_spec(text: str | PlannerSpec) -> PlannerSpec:
    """The ``PlannerSpec`` of ``text`` (syntax: the module docstring); a spec is returned as is."""
    if isinstance(text, PlannerSpec):
        return text
    whole = str(text)
    tokens = _split(whole, ":", whole)
    chain: list[tuple[str, dict[str, Any]]] = []
    for token in tokens:
        if "=" in token:
            if not chain:
                raise InputError(FIELD, whole, "starts with options; expected NAME[:KEY=VALUE,...], e.g. ga:n_gen=10")
            name, options = chain[-1]
            if options:
                raise InputError(FIELD, whole, f"two option lists after {name!r}: an option list belongs to the "
                                 "name right before it, so a wrapper's options go right after the wrapper's name "
                                 "(online:cache=DIR:ga:n_gen=10)")
            chain[-1] = (name, _options(token, whole))
            continue
        name = token.strip()
        if not name:
            raise InputError(FIELD, whole, "empty planner name; expected NAME[:KEY=VALUE,...], e.g. ga:n_gen=10")
        if not _NAME.match(name):
            raise InputError(FIELD, whole, f"{name!r} is not a planner name (see 'hetuav planners')")
        chain.append((name, {}))
    spec: PlannerSpec | None = None
    for name, options in reversed(chain):
        spec = PlannerSpec(name, options, spec)
    assert spec is not None
    return spec


# ---- formatting ---------------------------------------------------------------------------
def _format_value(value: Any) -> str:
    if isinstance(value, str) and value and not (_PLAIN_UNSAFE & set(value)):
        try:
            json.loads(value)
        except ValueError:
            return value  # reads back as the bare string
    return json.dumps(value, sort_keys=True, separators=(",", ":"))


def format_options(options: dict[str, Any]) -> str:
    """``KEY=VALUE,...`` (keys sorted), as in a spec."""
    return ",".join(f"{k}={_format_value(options[k])}" for k in sorted(options))


def format_spec(spec: PlannerSpec | str) -> str:
    """The canonical text of ``spec``: ``parse_spec(format_spec(s)) == s``."""
    spec = parse_spec(spec)
    text = spec.name + (f":{format_options(spec.options)}" if spec.options else "")
    return text if spec.inner is None else f"{text}:{format_spec(spec.inner)}"


# ---- building -----------------------------------------------------------------------------
def _online(spec: PlannerSpec) -> PlanTeacher:
    """``online[:cache=DIR]:SPEC``: offline planner SPEC's plan followed under the online rules
    (CCT, online legality) that the policy and the greedy planner obey (``PlanTeacher``);
    ``cache``: a directory where its plans are kept and reused (by instance, settings, seed)."""
    if spec.inner is None:
        raise InputError(FIELD, spec.name, "online wraps an offline planner: online:NAME, e.g. online:ga")
    options = dict(spec.options)
    cache = options.pop("cache", None)
    for key in options:
        raise InputError(key, options[key], "unknown option of the online wrapper; known: cache")
    if cache is not None and (not isinstance(cache, str) or not cache):
        raise InputError("cache", cache, "a directory name")
    inner = planner_from_spec(spec.inner)
    if inner.kind != "offline":
        raise InputError(FIELD, format_spec(spec), f"online wraps an offline planner; {inner.name} is online")
    return PlanTeacher(inner, cache_dir=cache)


WRAPPERS = {"online": _online}
"""Wrapper name -> builder of the wrapped planner from the whole spec."""


def planner_from_spec(text: str | PlannerSpec) -> OnlinePlanner | OfflinePlanner:
    """Build the planner that ``text`` (a spec, see the module docstring) names."""
    spec = parse_spec(text)
    if spec.name in WRAPPERS:
        return WRAPPERS[spec.name](spec)
    if spec.inner is not None:
        raise InputError(FIELD, format_spec(spec), f"{spec.name} is no wrapper, so {spec.inner.name!r} cannot follow it: "
                         f"options are KEY=VALUE (the wrappers: {', '.join(WRAPPERS)})")
    return get_planner(spec.name, **spec.options)
