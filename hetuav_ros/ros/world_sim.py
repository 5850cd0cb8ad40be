"""``world_sim``: the world simulator as a ROS 2 process (``WorldAgent`` on a ``RosTransport``).

Run (``scripts/launch_swarm.py`` starts it)::

    world_sim --ros-args -p run_id:=m1 -p scenario:=S2 -p instance_seed:=0 -p seed:=0 \\
              -p time_mode:=lockstep -p output_dir:=out/swarm

Parameters (``--ros-args -p name:=value`` or ``--params-file``):

================== ======== ===============================================================
name               type     meaning
================== ======== ===============================================================
run_id             string   mission id (required; the UAV nodes get the same)
instance           string   instance file (or ``scenario`` + ``instance_seed``)
scenario           string   S1..S4: generate the instance instead
instance_seed      int      seed of the generated instance (default 0)
seed               int      episode seed: perturbation draws, the deciding order
sim_config         string   JSON object of SimConfig fields that differ from the defaults
perturbation       string   JSON object of Perturbation fields (failure_prob, ...)
time_mode          string   ``lockstep`` (deterministic) or ``free`` (paced by wall time)
time_scale         double   free mode: simulation time units per wall second (default 10)
planner            string   the UAVs' planner spec, recorded in the schedule (default greedy)
output_dir         string   where schedule.json and metrics.json go ("" = nowhere)
record             string   Rerun part file of the world ("" = none)
recording_id       string   the mission's recording id
discovery_timeout  double   seconds to wait for every UAV (default 120)
decision_timeout   double   seconds before a silent decider is taken as failed (default 10)
death_grace        double   seconds a lost liveliness must last before the UAV is failed (0.45)
status             bool     print ``HETUAV_STATUS {json}`` progress lines on stdout
log_level          string   debug, info, warning, error (default info)
================== ======== ===============================================================

Exit status: 0 the mission is complete (every task done or failed as uncoverable after
failures) and its schedule validates; 1 incomplete (timeout, deadlock, open tasks) or an
invalid schedule; 2 bad parameters; 3 aborted (discovery failed). The same world over Zenoh,
with the same parameters: ``python -m hetuav_ros.ros.zenoh_nodes world ...`` (``roles.WorldRole``).
"""

from __future__ import annotations

import sys

from rclpy.node import Node

from ..transport import ros2
from .roles import EXIT_USAGE, WORLD_PARAMETERS, WorldRole


class WorldSimNode(Node):
    """The ROS 2 node of the world simulator: parameters in, ``WorldRole`` (``WorldAgent``) inside."""

    def __init__(self, context=None, executor=None):
        super().__init__("world_sim", context=context, start_parameter_services=False, enable_rosout=False)
        params = {name: self.declare_parameter(name, default).value for name, default in WORLD_PARAMETERS.items()}
        self.role = WorldRole(params, ros2.RosTransport(self, executor))
        self.params, self.log, self.agent = self.role.params, self.role.log, self.role.agent
        self.instance, self.transport = self.role.instance, self.role.transport


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``world_sim`` console script."""
    return ros2.run_node_main(WorldSimNode, "world_sim", args, usage_exit=EXIT_USAGE)


if __name__ == "__main__":
    sys.exit(main())
