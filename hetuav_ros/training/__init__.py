"""Training the policy: the PettingZoo env (``env``), rollout collection (``rollout``), the
imitation teachers (``improve``: planners followed as teachers, the rollout teacher) and
recurrent PPO with its command line (``ppo``, ``hetuav train``). It sits above the planners
(its teachers are planners); the policy's inference (``hetuav_ros.policy``) sits below them.

Importing this package imports no torch: ``ppo`` does; ``env``, ``rollout`` and ``improve``
do not. See docs/POLICY.md.
"""
