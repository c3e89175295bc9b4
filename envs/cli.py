"""``cheetah3 envs``: the Gymnasium ids, their classes, time limits and every keyword with
its default (``--json`` for a machine-readable list)."""

from __future__ import annotations

import argparse


def add_parser(subparsers) -> argparse.ArgumentParser:
    p = subparsers.add_parser(
        "envs",
        help="list the Gymnasium ids and their keywords",
        description="List the registered Gymnasium ids with their keywords and "
        "defaults (the layouts of observation, action, reward and info "
        "are in envs/base.py's docstring).",
    )
    p.add_argument("--json", action="store_true", help="print the list as JSON")
    p.set_defaults(handler=handle)
    return p


def describe() -> list[dict]:
    """One record per id: ``id``, ``entry_point``, ``max_episode_steps`` (default
    settings), ``summary`` (the task module's first docstring line) and ``keywords`` (name
    → the default the environment runs with, from a freshly made one)."""
    import sys

    from gymnasium.envs.registration import load_env_creator

    from cheetah3_gym.envs.runner import task_settings
    from cheetah3_gym.registration import ENVIRONMENTS

    out = []
    for env_id, (entry_point, steps) in ENVIRONMENTS.items():
        cls = load_env_creator(entry_point)
        env = cls()
        try:
            keywords = task_settings(env, {})
        finally:
            env.close()
        doc = (sys.modules[cls.__module__].__doc__ or "").strip().split("\n\n")[0]
        summary = " ".join(doc.split()).split(": ", 1)[-1]
        out.append(
            {
                "id": env_id,
                "entry_point": entry_point,
                "max_episode_steps": steps,
                "summary": summary,
                "keywords": keywords,
            }
        )
    return out


def handle(args) -> int:
    import textwrap

    records = describe()
    if args.json:
        import json

        print(json.dumps(records, indent=2, allow_nan=False))
        return 0
    for rec in records:
        print(f"{rec['id']}  ({rec['entry_point']}, {rec['max_episode_steps']} steps at 50 Hz by default)")
        print(f"  {rec['summary']}")
        print(
            textwrap.fill(
                "keywords: " + ", ".join(f"{k}={v!r}" for k, v in rec["keywords"].items()),
                width=100,
                initial_indent="  ",
                subsequent_indent="    ",
            )
        )
    print(
        "Make one with gym.make('cheetah3_gym:<id>', key=value, ...) or run the reference controller "
        "on it with `cheetah3 run --task <name> --set key=value`."
    )
    return 0
