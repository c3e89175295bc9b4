"""Gymnasium environments of the Cheetah 3 benchmark (paper Sec. IV), one task per file.

==========================  ===============================  =====================================
id                          class                            task
==========================  ===============================  =====================================
``Cheetah3/Treadmill-v0``   ``envs.treadmill.TreadmillEnv``  walk on a belt at scheduled speeds
``Cheetah3/Stairs-v0``      ``envs.stairs.StairsEnv``        blind climb to a platform
``Cheetah3/RopePull-v0``    ``envs.rope_pull.RopePullEnv``   random rope pulls, flat or stairs
==========================  ===============================  =====================================

``import cheetah3_gym`` registers the ids (``cheetah3_gym.registration``); the
module-qualified ``gym.make("cheetah3_gym:Cheetah3/Stairs-v0")`` needs no import. The base
class (``envs.base.Cheetah3Env``: the tick loop, episode end, info and the common
keywords) is split by concern: ``envs.constants``, ``envs.validation`` (the keyword checks
every task uses), ``envs.residuals`` (the action), ``envs.observations``, ``envs.rewards``
(the named ``_reward_*`` terms), ``envs.operator`` (the joystick operator) and
``envs.rendering``; ``envs.observers`` holds tick observers for measurements.
``envs.runner.run_task`` runs the reference controller on a task for a number of seeds.
This package imports nothing heavy by itself.
"""

ENV_IDS = ("Cheetah3/Treadmill-v0", "Cheetah3/Stairs-v0", "Cheetah3/RopePull-v0", "Cheetah3/Flat-v0")

__all__ = ["ENV_IDS"]
