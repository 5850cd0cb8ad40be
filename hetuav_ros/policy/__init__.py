"""The learned policy (paper section 4): network, torch-free inference, policy files, PPO.

Importing this package imports no torch: ``network`` and ``ppo`` do; ``features``,
``spec``, ``checkpoint``, ``numpy_policy`` and ``rollout`` do not. See docs/POLICY.md.
"""
