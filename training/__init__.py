"""Residual reinforcement learning on top of the reference controller (stable-baselines3).

``cheetah3 train`` (``training.cli``) trains a PPO or SAC residual on a task from a
per-task, per-algorithm TOML configuration (``training.config``, ``configs/``);
``training.trainer`` owns the run directory, checkpoints and exact resume;
``training.environment`` builds the envs and links to the score protocol (evaluation on
held-apart seeds with the protocol's per-episode score); ``training.export`` writes the
leaderboard's ONNX + JSON submission. Nothing else in the project imports this package,
and it imports torch and stable-baselines3 only when a run or an export starts.
"""
