"""The decentralised deployment: one UAV agent per UAV and a world simulator, exchanging
messages (``hetuav_ros.ros.messages``) over a transport (``hetuav_ros.transport``).

- ``messages``, ``belief``, ``uav_agent``, ``world_agent``: the swarm: the wire protocol and the
  logic, free of any middleware (no ROS import), below the node modules (tests/test_layers.py);
- ``roles``: a UAV process and the world process, given their parameters and a transport;
- ``uav_node``, ``world_sim``: the ROS 2 nodes (console scripts ``uav_node``, ``world_sim``);
- ``zenoh_nodes``: the same roles over Zenoh, and a Zenoh router (no rclpy);
- ``bridge_node``: the ROS 2 <-> Zenoh relay as a process (console script ``hetuav_bridge``);
- ``in_process``: a whole mission in one process (tests);
- ``launch``: starting, watching and cleaning up the node processes (``scripts/launch_swarm.py``).

docs/ROS.md describes the protocol, the time modes and the CCT countdown; docs/ZENOH.md
the Zenoh transport, the bridge and swarms over several hosts.
"""
