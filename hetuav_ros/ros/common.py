"""What the two node processes share: mission settings from parameters, logging, the loop.

No rclpy import at module level (the launch script reads ``MissionSpec`` too).
"""

from __future__ import annotations

import json
import logging
import signal
import sys
import time
from dataclasses import dataclass, field
from typing import Any, Callable

from ..core.config import Perturbation, SimConfig
from ..core.errors import InputError
from ..core.model import Instance

STATUS_PREFIX = "HETUAV_STATUS "
"""The world's progress lines on stdout (JSON after the prefix), read by the launch script."""
STOP_SIGNAL = signal.SIGUSR1
"""A served mission (``serve``) ends when the world gets this signal: it writes its results
and exits (the launcher sends it on SIGINT / SIGTERM)."""


@dataclass
class MissionSpec:
    """Everything every process of one mission must agree on (the world checks the digest)."""

    run_id: str
    instance_path: str = ""
    scenario: str = ""
    instance_seed: int = 0
    seed: int = 0
    sim: dict[str, Any] = field(default_factory=dict)
    """SimConfig fields that differ from the defaults (e.g. {"cct": false})."""

    def instance(self) -> Instance:
        from ..core.generator import generate_scenario
        from ..core.instance_io import load_instance

        if bool(self.instance_path) == bool(self.scenario):
            raise InputError("instance / scenario", (self.instance_path, self.scenario),
                             "give exactly one: an instance file or a scenario name")
        if self.instance_path:
            return load_instance(self.instance_path)
        return generate_scenario(self.scenario, int(self.instance_seed))

    def sim_config(self) -> SimConfig:
        try:
            return SimConfig(**self.sim)
        except TypeError as e:
            raise InputError("sim_config", self.sim, str(e)) from None


def parse_json_param(name: str, text: str) -> dict[str, Any]:
    try:
        value = json.loads(text or "{}")
    except json.JSONDecodeError as e:
        raise InputError(name, text, f"not JSON: {e}") from None
    if not isinstance(value, dict):
        raise InputError(name, text, "expected a JSON object")
    return value


def perturbation_from(d: dict[str, Any]) -> Perturbation:
    try:
        return Perturbation(**d)
    except TypeError as e:
        raise InputError("perturbation", d, str(e)) from None


def setup_logging(name: str, level: str = "info") -> logging.Logger:
    """Log lines on stderr, ``<time> <name> <LEVEL> message`` (stdout stays for status lines)."""
    lvl = getattr(logging, str(level).upper(), None)
    if not isinstance(lvl, int):
        raise InputError("log_level", level, "one of debug, info, warning, error")
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(logging.Formatter("%(asctime)s.%(msecs)03d %(name)s %(levelname)s %(message)s", "%H:%M:%S"))
    root = logging.getLogger("hetuav")
    root.handlers[:] = [handler]
    root.setLevel(lvl)
    root.propagate = False
    return logging.getLogger(f"hetuav.{name}")


def run_loop(spin_once: Callable[[float], None], tick: Callable[[], None], finished: Callable[[], bool],
             period: float, max_wall: float | None = None) -> bool:
    """Spin and tick until ``finished()``; False when ``max_wall`` seconds passed first."""
    t0 = time.monotonic()
    while not finished():
        spin_once(period)
        tick()
        if max_wall is not None and time.monotonic() - t0 > max_wall:
            return False
    return True
