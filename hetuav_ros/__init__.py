"""hetuav: decentralised task allocation for heterogeneous UAV fleets.

The core (``hetuav_ros.core``) imports no ROS, torch or zenoh.
"""

__version__ = "0.1.0"
