"""Fault injection for the multi-process tests (``tests/test_ros_multiprocess.py``).

On ``PYTHONPATH`` with ``HETUAV_HOLD_START=<file>`` set, the world simulator process
(``__node:=world_sim``) holds its mission start until ``<file>`` exists, and keeps
publishing its discovery states meanwhile. Discovery is otherwise unchanged: the start
happens at the first tick after the file appears at which the world's own start rule
holds. A test can so stop a UAV (SIGSTOP) once discovery is complete and let the mission
start while the UAV is stopped, which a loaded machine does by chance. Every other process
(and the world without the variable) is left alone.
"""

import os
import sys

_flag = os.environ.get("HETUAV_HOLD_START")
if _flag and any(a.endswith("__node:=world_sim") for a in sys.argv):
    from hetuav_ros.ros import world_agent as _world_agent

    _start = _world_agent.WorldAgent._start

    def _held_start(self, now, missing=()):
        if os.path.exists(_flag):
            return _start(self, now, missing)
        if now - self.last_publish_wall >= 0.5:
            self._publish_state(now, [])
        return None

    _world_agent.WorldAgent._start = _held_start
