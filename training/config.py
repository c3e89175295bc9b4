"""Training configuration: one TOML file per task and algorithm in ``training/configs/``.

A configuration is a table of sections, each with a closed set of keys (unknown keys fail,
naming the valid ones):

=============  =========================================================================
section        keys
=============  =========================================================================
(top level)    ``task`` (``treadmill``, ``stairs``, ``rope-pull``, ``multi``: episodes drawn
               across a protocol's tasks, ``training.multitask``), ``algorithm``
               (``ppo``, ``sac``)
``[run]``      ``timesteps``, ``n_envs``, ``seed``, ``checkpoint_every``, ``keep_checkpoints``,
               ``eval_every`` (0: no periodic evaluation), ``eval_episodes``,
               ``eval_seed`` (first held-apart evaluation seed), ``eval_protocol``,
               ``eval_max_steps`` (0: whole episodes; tests shorten them), ``eval_workers``
               (evaluation processes; 0: ``n_envs``; 1: in this process), ``episode_steps``
               (time limit of a training episode; 0: the task's own), ``backend``
               (``subproc``: worker processes; ``ray``: Ray actors, ``training.vecenv``),
               ``envs_per_worker`` (envs each worker steps in sequence; ``n_envs`` a
               multiple of it), ``address`` (Ray cluster; ``""``: a local instance)
``[env]``      keywords of the training environment: ``residual``, ``residual_scale``, the
               controller keywords (``controller``, ``gait``, ...), task keywords
               (``speeds``, ``terrain``, ...), and a ``[env.reward_weights]`` table
               (``envs.base.RewardWeights`` fields). The environment checks names and values.
               ``multi`` takes the shared keywords, ``protocol``, ``tasks``,
               ``task_weights``, ``observe_task`` (a bool: the task's one-hot in the
               observation, ``training.multitask``) and ``[env.task_keywords.<task>]``
               tables (a curriculum: keywords that replace the protocol's in that task's
               training episodes, never in its evaluation).
``[normalize]`` ``VecNormalize``: ``norm_obs``, ``norm_reward``, ``clip_obs``, ``clip_reward``
``[algo]``     keyword arguments of the stable-baselines3 algorithm (``PPO`` or ``SAC``),
               checked against its signature
``[policy]``   ``net_arch`` (list of layer widths), ``activation`` (``tanh``, ``relu``,
               ``elu``), ``log_std_init``, ``zero_init_action`` (the mean action starts at
               exactly 0: the policy starts as the reference controller)
=============  =========================================================================

Layers, lowest first: the packaged file ``configs/<task>_<algorithm>.toml``; a user's
``--config FILE`` (any subset of the keys); the command line's flags; ``--override
SECTION.KEY=VALUE`` entries. The resolved table is written to the run directory as
``config.toml`` (``dump_toml``), which ``--resume`` reads back.
"""

from __future__ import annotations

import copy
import inspect
import math
import tomllib
from pathlib import Path
from typing import Any

CONFIG_DIR = Path(__file__).parent / "configs"
TASKS = ("treadmill", "stairs", "rope-pull", "multi")
ALGORITHMS = ("ppo", "sac")
RESIDUALS = ("forces", "footholds", "joint_torques", "gait_timing")
ACTIVATIONS = ("tanh", "relu", "elu")

RUN_KEYS: dict[str, type] = {
    "timesteps": int,
    "n_envs": int,
    "seed": int,
    "checkpoint_every": int,
    "keep_checkpoints": int,
    "eval_every": int,
    "eval_episodes": int,
    "eval_seed": int,
    "eval_protocol": str,
    "eval_max_steps": int,
    "eval_workers": int,
    "episode_steps": int,
    "backend": str,
    "envs_per_worker": int,
    "address": str,
}
#: Where the training envs run (``training.vecenv.make_vec_env``).
BACKENDS = ("subproc", "ray", "inprocess")
NORMALIZE_KEYS: dict[str, type] = {
    "norm_obs": bool,
    "norm_reward": bool,
    "clip_obs": float,
    "clip_reward": float,
}
POLICY_KEYS: dict[str, type] = {
    "net_arch": list,
    "activation": str,
    "log_std_init": float,
    "zero_init_action": bool,
}
#: Algorithm arguments the trainer sets itself.
RESERVED_ALGO_KEYS = (
    "policy",
    "env",
    "seed",
    "device",
    "tensorboard_log",
    "policy_kwargs",
    "verbose",
    "_init_setup_model",
)
SECTIONS = ("run", "env", "normalize", "algo", "policy")


class ConfigError(ValueError):
    """A configuration key or value that is not valid (the message names it)."""


def default_config_path(task: str, algorithm: str) -> Path:
    check_choice("task", task, TASKS)
    check_choice("algorithm", algorithm, ALGORITHMS)
    return CONFIG_DIR / f"{task}_{algorithm}.toml"


def check_choice(name: str, value: Any, choices) -> None:
    if value not in choices:
        raise ConfigError(f"{name} = {value!r}: expected one of {list(choices)}")


def read_toml(path: str | Path) -> dict:
    p = Path(path)
    if not p.is_file():
        raise ConfigError(f"config file {str(p)!r} does not exist")
    try:
        with open(p, "rb") as fh:
            return tomllib.load(fh)
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"config file {str(p)!r}: not valid TOML ({exc})") from None


def merge(base: dict, over: dict) -> dict:
    """``over`` on top of ``base`` (tables merged key by key, other values replaced)."""
    out = copy.deepcopy(base)
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(out.get(k), dict):
            out[k] = merge(out[k], v)
        else:
            out[k] = copy.deepcopy(v)
    return out


def parse_override(text: str) -> dict:
    """``algo.learning_rate=1e-4`` → ``{"algo": {"learning_rate": 1e-4}}`` (the value is read
    as a TOML value; a bare word is a string)."""
    if "=" not in text:
        raise ConfigError(f"--override {text!r}: expected SECTION.KEY=VALUE, e.g. algo.learning_rate=1e-4")
    key, raw = (s.strip() for s in text.split("=", 1))
    parts = key.split(".")
    if len(parts) < 2 or not all(parts):
        raise ConfigError(
            f"--override {text!r}: expected SECTION.KEY=VALUE with SECTION one of {list(SECTIONS)}"
        )
    try:
        value = tomllib.loads(f"v = {raw}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw
    out: dict = {}
    node = out
    for p in parts[:-1]:
        node = node.setdefault(p, {})
    node[parts[-1]] = value
    return out


def _check_keys(section: str, table: dict, allowed) -> None:
    bad = sorted(set(table) - set(allowed))
    if bad:
        raise ConfigError(f"unknown key(s) {bad} in [{section}]: expected names from {sorted(allowed)}")


def _check_typed(section: str, table: dict, spec: dict[str, type]) -> None:
    _check_keys(section, table, spec)
    for k, v in table.items():
        want = spec[k]
        if want is float:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        elif want is int:
            ok = isinstance(v, int) and not isinstance(v, bool)
        else:
            ok = isinstance(v, want)
        if not ok:
            raise ConfigError(f"[{section}] {k} = {v!r}: expected a {want.__name__}")


def algorithm_class(algorithm: str):
    """The stable-baselines3 class of an algorithm (SAC: ``training.residual_sac.ResidualSAC``)."""
    check_choice("algorithm", algorithm, ALGORITHMS)
    if algorithm == "sac":
        from cheetah3_gym.training.residual_sac import ResidualSAC

        return ResidualSAC
    from stable_baselines3 import PPO

    return PPO


def validate(cfg: dict) -> dict:
    """Check every section of a merged configuration; return it (unchanged)."""
    _check_keys("top level", cfg, ("task", "algorithm", *SECTIONS))
    for s in SECTIONS:
        if s in cfg and not isinstance(cfg[s], dict):
            raise ConfigError(f"[{s}] must be a table, got {cfg[s]!r}")
    check_choice("task", cfg.get("task"), TASKS)
    check_choice("algorithm", cfg.get("algorithm"), ALGORITHMS)
    run = cfg.setdefault("run", {})
    _check_typed("run", run, RUN_KEYS)
    for key in ("eval_workers", "episode_steps"):  # later additions: runs without them read as 0
        run.setdefault(key, 0)
    # Later additions: runs without them ran one env per SubprocVecEnv process.
    run.setdefault("backend", "subproc")
    run.setdefault("envs_per_worker", 1)
    run.setdefault("address", "")
    missing = sorted(set(RUN_KEYS) - set(run))
    if missing:
        raise ConfigError(f"[run] lacks key(s) {missing}")
    for k in ("timesteps", "n_envs", "checkpoint_every", "keep_checkpoints", "eval_episodes"):
        if run[k] < 1:
            raise ConfigError(f"[run] {k} = {run[k]!r}: expected an int >= 1")
    for k in ("seed", "eval_every", "eval_seed", "eval_max_steps", "eval_workers", "episode_steps"):
        if run[k] < 0:
            raise ConfigError(f"[run] {k} = {run[k]!r}: expected an int >= 0")
    check_choice("[run] backend", run["backend"], BACKENDS)
    if run["envs_per_worker"] < 1:
        raise ConfigError(f"[run] envs_per_worker = {run['envs_per_worker']!r}: expected an int >= 1")
    if run["n_envs"] % run["envs_per_worker"]:
        raise ConfigError(
            f"[run] n_envs = {run['n_envs']!r}: expected a multiple of "
            f"envs_per_worker = {run['envs_per_worker']}"
        )
    if run["address"] and run["backend"] != "ray":
        raise ConfigError(
            f"[run] address = {run['address']!r}: a cluster address needs backend = 'ray' "
            f"(backend = {run['backend']!r})"
        )
    from cheetah3_gym.scores.private import PRIVATE_SEED_MIN

    if run["eval_seed"] + run["eval_episodes"] > PRIVATE_SEED_MIN:
        raise ConfigError(
            f"[run] eval_seed = {run['eval_seed']!r}: evaluation seeds must stay below {PRIVATE_SEED_MIN} "
            "(2**40 and up is the private split's range, scores.private)"
        )
    env = cfg.setdefault("env", {})
    check_choice("[env] residual", env.get("residual"), RESIDUALS)
    if "reward_weights" in env:
        from dataclasses import fields

        from cheetah3_gym.envs.base import RewardWeights

        if not isinstance(env["reward_weights"], dict):
            raise ConfigError(f"[env.reward_weights] must be a table, got {env['reward_weights']!r}")
        _check_keys("env.reward_weights", env["reward_weights"], [f.name for f in fields(RewardWeights)])
    if cfg["task"] == "multi":
        from cheetah3_gym.training.multitask import SHARED_KEYWORDS

        _check_keys(
            "env",
            env,
            (*SHARED_KEYWORDS, "protocol", "tasks", "task_weights", "observe_task", "task_keywords"),
        )
        curriculum = env.get("task_keywords", {})
        if not isinstance(curriculum, dict) or not all(isinstance(v, dict) for v in curriculum.values()):
            raise ConfigError(
                f"[env.task_keywords] = {curriculum!r}: expected one table per task, e.g. "
                "[env.task_keywords.treadmill] speeds = [2.0, 2.5]"
            )
        if not isinstance(env.get("observe_task", False), bool):
            raise ConfigError(
                f"[env] observe_task = {env['observe_task']!r}: expected true or false (append the "
                "task's one-hot to the observation, training.multitask)"
            )
        if env.get("protocol", run["eval_protocol"]) != run["eval_protocol"]:
            raise ConfigError(
                f"[env] protocol = {env['protocol']!r}: a multi-task run trains on the tasks of the "
                f"protocol it is evaluated on ([run] eval_protocol = {run['eval_protocol']!r})"
            )
    else:
        import gymnasium as gym
        from gymnasium.envs.registration import load_env_creator

        import cheetah3_gym.registration  # noqa: F401
        from cheetah3_gym.envs.runner import TASKS as ENV_TASKS

        cls = load_env_creator(gym.spec(ENV_TASKS[cfg["task"]]).entry_point)
        valid = cls.valid_keywords() - {"render_mode", "width", "height", "params", "randomization"}
        _check_keys("env", env, valid)
    _check_typed("normalize", cfg.setdefault("normalize", {}), NORMALIZE_KEYS)
    pol = cfg.setdefault("policy", {})
    _check_typed("policy", pol, POLICY_KEYS)
    if "net_arch" in pol and not (
        pol["net_arch"]
        and all(isinstance(n, int) and not isinstance(n, bool) and n >= 1 for n in pol["net_arch"])
    ):
        raise ConfigError(f"[policy] net_arch = {pol['net_arch']!r}: expected a list of layer widths >= 1")
    if "activation" in pol:
        check_choice("[policy] activation", pol["activation"], ACTIVATIONS)
    algo = cfg.setdefault("algo", {})
    allowed = [p for p in _init_keywords(algorithm_class(cfg["algorithm"])) if p not in RESERVED_ALGO_KEYS]
    _check_keys("algo", algo, allowed)
    return cfg


def _init_keywords(cls) -> list[str]:
    """Named parameters of ``cls.__init__``, following ``**kwargs`` up the class tree."""
    names: list[str] = []
    for klass in cls.__mro__:
        init = klass.__dict__.get("__init__")
        if init is None:
            continue
        params = inspect.signature(init).parameters.values()
        names += [
            p.name for p in params if p.name != "self" and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
        ]
        if not any(p.kind == p.VAR_KEYWORD for p in params):
            break
    return names


def load_config(
    task: str, algorithm: str, user_file: str | Path | None = None, overrides: list[dict] | None = None
) -> dict:
    """The packaged configuration of (task, algorithm), with a user file and overrides on
    top, validated."""
    cfg = read_toml(default_config_path(task, algorithm))
    if user_file is not None:
        user = read_toml(user_file)
        for key, want in (("task", task), ("algorithm", algorithm)):
            if key in user and user[key] != want:
                raise ConfigError(
                    f"config file {str(user_file)!r}: {key} = {user[key]!r} but the command "
                    f"line asks for {want!r}"
                )
        cfg = merge(cfg, user)
    for o in overrides or []:
        cfg = merge(cfg, o)
    return validate(cfg)


# ------------------------------------------------------------------------------------------
def _toml_value(v: Any) -> str:
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            raise ConfigError(f"cannot write {v!r} to TOML")
        return repr(v)
    if isinstance(v, str):
        return '"' + v.replace("\\", "\\\\").replace('"', '\\"') + '"'
    if isinstance(v, (list, tuple)):
        return "[" + ", ".join(_toml_value(x) for x in v) + "]"
    raise ConfigError(f"cannot write {v!r} ({type(v).__name__}) to TOML")


def dump_toml(cfg: dict) -> str:
    """TOML text of a configuration (scalars, lists and nested tables)."""
    lines: list[str] = []

    def table(prefix: str, t: dict) -> None:
        scalars = {k: v for k, v in t.items() if not isinstance(v, dict)}
        subs = {k: v for k, v in t.items() if isinstance(v, dict)}
        if prefix and (scalars or not subs):
            lines.append(f"\n[{prefix}]")
        for k, v in scalars.items():
            lines.append(f"{k} = {_toml_value(v)}")
        for k, v in subs.items():
            table(f"{prefix}.{k}" if prefix else k, v)

    table("", cfg)
    return "\n".join(lines).lstrip("\n") + "\n"
