"""Application-level code above the envs: the robot's own bus (LCM channels of a run, live
or in an event log), the replay of a log and the plots of a run.

``cheetah3_gym.app.bus`` (channels, encoders, the live bus, the log writer),
``cheetah3_gym.app.replay`` (``cheetah3 replay``), ``cheetah3_gym.app.plot``
(``cheetah3 plot``); the message types are ``cheetah3_gym.app.cheetah3_lcm`` (``.lcm``
definitions beside the Python that ``lcm-gen`` made of them; after changing a definition,
regenerate from the repository root with
``lcm-gen -p --ppath cheetah3_gym/app cheetah3_gym/app/cheetah3_lcm/*.lcm``, and never edit
the Python by hand: a test holds it to lcm-gen's output).
"""

DEFAULT_URL = "udpm://239.255.76.67:7667?ttl=0"
"""LCM's default multicast group with ``ttl=0``: traffic stays on this machine."""
