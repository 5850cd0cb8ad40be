"""The learned policy (paper section 4): network, torch-free inference, policy files.

Importing this package imports no torch: ``network`` does; ``features``, ``spec``,
``checkpoint`` and ``numpy_policy`` do not. Training (PPO, rollouts, teachers, the env) is
``hetuav_ros.training``. See docs/POLICY.md.
"""
