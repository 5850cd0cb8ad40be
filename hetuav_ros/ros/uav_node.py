"""``uav_node``: one UAV of the swarm as its own ROS 2 process (``UavAgent`` on a ``RosTransport``).

Run (``scripts/launch_swarm.py`` starts one per UAV)::

    uav_node --ros-args -p uav:=3 -p run_id:=m1 -p scenario:=S2 -p instance_seed:=0 \\
             -p seed:=0 -p planner:=policy

Parameters (declared the ROS 2 way; ``--ros-args -p name:=value`` or ``--params-file``):

============== ======== ===================================================================
name           type     meaning
============== ======== ===================================================================
uav            int      this UAV's id, 0..n-1 (required)
run_id         string   mission id; messages of other missions are ignored (required)
instance       string   instance file (or ``scenario`` + ``instance_seed``)
scenario       string   S1..S4: generate the instance instead
instance_seed  int      seed of the generated instance (default 0)
seed           int      episode seed (planner randomness; must equal the world's)
planner        string   online planner spec (``planners/spec.py``): ``greedy`` (default),
                        ``policy``, ``policy:strategy=sample,n_samples=5``
sim_config     string   JSON object of SimConfig fields that differ from the defaults
record         string   Rerun part file for this UAV's decisions ("" = none)
recording_id   string   the mission's recording id (with ``record``)
log_level      string   debug, info, warning, error (default info)
stats_file     string   JSON file for this UAV's stats and per-decision timings, written
                        when the mission ends ("" = none; the launcher reads them)
============== ======== ===================================================================

The node follows the simulation clock (``use_sim_time``). It imports no torch: the policy
runs on its numpy inference path. Exit status: 0 when the mission ended, 1 when the world
simulator was lost, 2 on bad parameters. The same UAV over Zenoh, with the same parameters:
``python -m hetuav_ros.ros.zenoh_nodes uav ...`` (``roles.UavRole`` is what both run).
"""

from __future__ import annotations

import sys

from rclpy.node import Node
from rclpy.parameter import Parameter

from ..transport import ros2
from .roles import UAV_PARAMETERS, UavRole


class UavNode(Node):
    """The ROS 2 node of one UAV: parameters in, ``UavRole`` (``UavAgent`` on a ``RosTransport``) inside."""

    def __init__(self, context=None, executor=None):
        overrides = [Parameter("use_sim_time", Parameter.Type.BOOL, True)]
        # The name is fixed before the parameters are read; rename with --ros-args -r __node:=uav_3.
        super().__init__("uav", context=context, start_parameter_services=False, enable_rosout=False,
                         parameter_overrides=overrides)
        params = {name: self.declare_parameter(name, default).value for name, default in UAV_PARAMETERS.items()}
        self.role = UavRole(params, ros2.RosTransport(self, executor))
        self.log, self.agent, self.transport = self.role.log, self.role.agent, self.role.transport


def main(args: list[str] | None = None) -> int:
    """Entry point of the ``uav_node`` console script (Humble/Jazzy/Kilted alike: no ``with rclpy.init()``)."""
    return ros2.run_node_main(UavNode, "uav_node", args, usage_exit=2)


if __name__ == "__main__":
    sys.exit(main())
