"""The task keywords as command-line options, shared by ``cheetah3 run`` and ``cheetah3
train`` (and any command that makes a task environment): :data:`TASK_OPTIONS` and
:func:`add_task_options` add them to a parser, :func:`task_keywords` reads them back; the
gaits that a run may name (:data:`GAIT_NAMES`). Values written as text follow
:mod:`cheetah3_gym.envs.keywords`.
"""

from __future__ import annotations

import argparse
import math

from cheetah3_gym.envs.keywords import parse_numbers, parse_setting
from cheetah3_gym.errors import CommandError

#: Gaits ready to use, with what the blind stack holds (``benchmarks/stack_cases.py``; top
#: speeds from ``cheetah3 reproduce``: 10 s without a fall on each of 3 seeds, MPC).
READY_GAITS: dict[str, str] = {
    "stand": "every run starts in it; QP holds a 300 N push",
    "trot": "MPC to 2 m/s, turning (π rad/s), sideways (1 m/s), both knee directions; QP 0.5 m/s; every task",
    "trot-run": "flying trot, MPC to 3 m/s",
    "bound": "MPC to 2 m/s (2.5 m/s: 1 fall in 3)",
    "pace": "MPC to 2 m/s",
    "pronk": "MPC to 1.5 m/s",
    "gallop": "rotary gallop, MPC to 3 m/s",
    "walk": "MPC to 0.5 m/s",
}
#: Registered (``controllers.gait.GAITS``) but not tuned on this plant, with what a flat run
#: did (none at present: every registered gait is in ``READY_GAITS``).
UNTUNED_GAITS: dict[str, str] = {}
GAIT_NAMES: tuple[str, ...] = (*READY_GAITS, *UNTUNED_GAITS)

#: Task keywords reachable as options: name → (kind, help). Kinds: float, int, range (two
#: numbers), floats (one or more), or a tuple of choices.
TASK_OPTIONS: dict[str, tuple[object, str]] = {
    "rise": ("float", "stairs, rope-pull on stairs: step rise, m (default 0.178)"),
    "run": ("float", "stairs, rope-pull on stairs: step run, m (default 0.279)"),
    "steps": ("int", "stairs, rope-pull on stairs: number of steps (default 4)"),
    "stairs_width": ("float", "stairs: staircase width, m (default 1.5)"),
    "start_x": ("float", "stairs: distance to the first riser, m (default 0.8)"),
    "speeds": ("floats", "treadmill: belt speeds, m/s, comma separated (default 0.5,1,1.5,2,2.5)"),
    "hold_s": ("float", "treadmill: s at each speed (default 4)"),
    "belt_acceleration": ("float", "treadmill: m/s^2 between speeds (default 0.5)"),
    "belt_length": ("float", "treadmill: belt length, m (default 4)"),
    "belt_width": ("float", "treadmill: belt width, m (default 2)"),
    "terrain": (("flat", "stairs"), "rope-pull: flat ground or the stairs (default flat)"),
    "strength": ("range", "rope-pull: peak tension range LOW,HIGH, N (default 105,205 flat; 40,120 stairs)"),
    "pull_duration": ("range", "rope-pull: pull length range LOW,HIGH, s (default 0.2,0.6)"),
    "interval": ("range", "rope-pull: time between pulls LOW,HIGH, s (default 1.5,3 flat; 2.5,4 stairs)"),
    "first_pull_s": ("float", "rope-pull: start of the first pull, s (default 2.5)"),
    "elevation_deg": ("range", "rope-pull: pull elevation range LOW,HIGH, degrees (default 0,30)"),
    "rope_length": ("float", "rope-pull: drawn rope length, m (default 1.5)"),
    "episode_s": ("float", "rope-pull on flat ground: episode length, s (default 15)"),
}

#: Keywords that have their own option (``--set`` refuses them, naming the option).
DEDICATED = {
    "controller": "--controller",
    "gait": "--gait",
    "estimator": "--estimator",
    "knees": "--knees",
    "seed": "--seed",
    "episodes": "--episodes",
    "video": "--video",
    "render_mode": "--video",
    "max_episode_steps": "--duration",
    "progress": "--json",
}


def _number(text: str, what: str = "a number") -> float:
    try:
        v = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected {what}") from None
    if not math.isfinite(v):
        raise argparse.ArgumentTypeError(f"{text!r}: expected {what} (finite)")
    return v


def _int(text: str, lo: int, what: str) -> int:
    try:
        v = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r}: expected {what}") from None
    if v < lo:
        raise argparse.ArgumentTypeError(f"{text!r}: expected {what}")
    return v


def _positive_int(text: str) -> int:
    return _int(text, 1, "a positive integer")


def _numbers(count: int | None):
    def parse(text: str) -> tuple[float, ...]:
        try:
            if count is None:
                return parse_numbers(text, "", min_count=1)
            return parse_numbers(text, "", min_count=count, max_count=count)
        except ValueError as exc:
            raise argparse.ArgumentTypeError(str(exc).strip()) from None

    return parse


def _setting(text: str) -> tuple[str, object]:
    try:
        return parse_setting(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def add_task_options(t) -> None:
    """Add the task keywords of :data:`TASK_OPTIONS` as options (``--rise 0.15``) and
    ``--set KEY=VALUE`` (dest ``settings``) to a parser or argument group; other
    subcommands that make a task environment use the same options, and
    :func:`task_keywords` reads them back."""
    for name, (kind, text) in TASK_OPTIONS.items():
        flag = "--" + name.replace("_", "-")
        if isinstance(kind, tuple):
            t.add_argument(flag, dest=name, default=None, choices=kind, help=text)
        elif kind == "int":
            t.add_argument(flag, dest=name, type=_positive_int, default=None, metavar="N", help=text)
        elif kind == "float":
            t.add_argument(flag, dest=name, type=_number, default=None, metavar="X", help=text)
        else:
            t.add_argument(
                flag,
                dest=name,
                type=_numbers(2 if kind == "range" else None),
                default=None,
                metavar="LOW,HIGH" if kind == "range" else "V1,V2,...",
                help=text,
            )
    t.add_argument(
        "--set",
        dest="settings",
        type=_setting,
        action="append",
        default=[],
        metavar="KEY=VALUE",
        help="any task keyword (`cheetah3 envs` lists them): numbers, true/false, none, "
        "tuples as a,b; e.g. --set operator_gain=0 --set sensor_noise=false",
    )


def task_keywords(args, kw: dict | None = None) -> dict:
    """The task keywords given by :func:`add_task_options`' options, added to ``kw``:
    ``--set`` refuses keywords that have an option of their own here (:data:`DEDICATED`)
    and keywords given twice, with :class:`CommandError`."""
    kw = {} if kw is None else kw
    for name in TASK_OPTIONS:
        if getattr(args, name, None) is not None:
            kw[name] = getattr(args, name)
    for key, value in getattr(args, "settings", ()):
        if key in DEDICATED:
            raise CommandError(f"--set {key}=...: use {DEDICATED[key]}")
        if key in kw:
            also = {"sensor_noise": "--no-noise", "contact_detection": "--no-contact-detection"}.get(
                key, _flag(key)
            )
            raise CommandError(f"--set {key}=...: {key} is given twice (also as {also})")
        kw[key] = value
    return kw


def _flag(name: str) -> str:
    return "--" + name.replace("_", "-")
