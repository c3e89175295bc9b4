"""Export a trained run as a leaderboard submission: ``NAME.onnx`` plus ``NAME.json``.

The graph is ``training.onnx_graph.build_onnx``'s (its docstring gives the layout): the
same bytes that the run's evaluations ran, so the exported policy plays the evaluated
episodes again on the same seeds.

Sidecar JSON (``cheetah3-policy/1``): ``residual``, ``residual_scale``, ``env_kwargs`` (the
controller keywords), ``obs_dim``, ``action_dim``, ``observation_normalization`` (``null``:
folded), ``author``, ``description``, ``trained_on`` (the training env's id and keywords,
the run's algorithm, steps and configuration; ``command``: the ``cheetah3 train`` command
line that made the run, as a shell string, and ``resume_commands`` if it was resumed; the
git revision and package version; a multi-task run's ``protocol`` and ``tasks``),
``onnx_sha256``. The scorer only checks that ``trained_on`` is an object: it is there for
a reader who wants to train the entry again.
"""

from __future__ import annotations

import hashlib
import json
import shlex
from pathlib import Path

import numpy as np

from cheetah3_gym.files import write_atomic
from cheetah3_gym.scores.policy import POLICY_FORMAT
from cheetah3_gym.training.config import ConfigError, read_toml
from cheetah3_gym.training.environment import ENV_IDS, MULTI, evaluation_tasks, submission_env_kwargs
from cheetah3_gym.training.onnx_graph import build_onnx
from cheetah3_gym.training.trainer import list_checkpoints, model_class

FORMAT = POLICY_FORMAT


def policy_source(run_dir: str | Path, which: str = "best") -> Path:
    """The directory (with ``model.zip`` and ``vecnormalize.pkl``) of the run's ``best``
    model (best evaluation score) or its ``latest`` checkpoint."""
    d = Path(run_dir)
    if not (d / "config.toml").exists():
        raise ConfigError(f"{str(d)!r} is not a run directory (no config.toml)")
    if which not in ("best", "latest"):
        raise ConfigError(f"which = {which!r}: expected 'best' or 'latest'")
    if which == "best" and (d / "best" / "model.zip").exists():
        return d / "best"
    ckpts = list_checkpoints(d)
    if not ckpts:
        raise ConfigError(f"{str(d)!r} has no checkpoint and no best model to export")
    return ckpts[-1]


def load_policy(run_dir: str | Path, which: str = "best"):
    """(model, VecNormalize or None, resolved config, source dir) of a run (our own files)."""
    import pickle

    cfg = read_toml(Path(run_dir) / "config.toml")
    src = policy_source(run_dir, which)
    model = model_class(cfg["algorithm"]).load(src / "model.zip", device="cpu")
    norm = None
    if (src / "vecnormalize.pkl").exists():
        with open(src / "vecnormalize.pkl", "rb") as fh:  # the run's own statistics, not a submission
            norm = pickle.load(fh)
    return model, norm, cfg, src


def torch_actions(model, norm, obs: np.ndarray) -> np.ndarray:
    """The torch policy's deterministic actions (before the env's clipping) for raw
    observations, through the run's normalisation: what the ONNX graph must reproduce."""
    import torch

    o = norm.normalize_obs(obs) if norm is not None else obs
    with torch.no_grad():
        t = torch.as_tensor(np.asarray(o), dtype=torch.float32)
        return model.policy._predict(t, deterministic=True).numpy()


def _shell(argv) -> str | None:
    """A command line (``run.json``'s list) as one string a shell runs as it ran."""
    return shlex.join(str(a) for a in argv) if isinstance(argv, list) and argv else None


def _provenance(cfg: dict, run_info: dict) -> dict:
    """How the run was made: its training command (and the ``--resume`` commands that
    continued it), the git revision and package version it ran at, and for a multi-task
    run the protocol and tasks its episodes were drawn from."""
    out: dict = {
        "command": _shell(run_info.get("command")),
        "git": run_info.get("git"),
        "package_version": run_info.get("version"),
    }
    resumed = [_shell(r.get("command")) for r in run_info.get("resumed", [])]
    if resumed:
        out["resume_commands"] = resumed
    if cfg["task"] == MULTI:
        protocol = cfg["env"].get("protocol", cfg["run"]["eval_protocol"])
        out["protocol"] = protocol
        out["tasks"] = evaluation_tasks(MULTI, cfg["env"], protocol)[0]
    return out


def export(
    run_dir: str | Path, out: str | Path, *, which: str = "best", author: str = "", description: str = ""
) -> tuple[Path, Path]:
    """Write ``out`` (``.onnx``) and its sidecar ``.json``; return both paths."""
    out = Path(out)
    if out.suffix != ".onnx":
        raise ConfigError(f"--out {str(out)!r}: expected a file name ending in .onnx")
    model, norm, cfg, src = load_policy(run_dir, which)
    onnx_model = build_onnx(model, norm, cfg["algorithm"])
    data = onnx_model.SerializeToString()
    out.parent.mkdir(parents=True, exist_ok=True)
    write_atomic(out, data)
    env = dict(cfg["env"])
    run_info = {}
    if (Path(run_dir) / "run.json").exists():
        run_info = json.loads((Path(run_dir) / "run.json").read_text())
    state = {}
    if (src / "eval.json").exists():
        ev = json.loads((src / "eval.json").read_text())
        state = {"env_steps": ev.get("env_steps"), "eval_score_mean": ev.get("score_mean")}
    elif (src / "state.json").exists():
        state = {"env_steps": json.loads((src / "state.json").read_text())["num_timesteps"]}
    sidecar = {
        "format": FORMAT,
        "residual": env["residual"],
        "residual_scale": float(env.get("residual_scale", 1.0)),
        "env_kwargs": submission_env_kwargs(env),
        "obs_dim": int(model.observation_space.shape[0]),
        "action_dim": int(model.action_space.shape[0]),
        "observation_normalization": None,
        "author": author,
        "description": description
        or (
            f"{cfg['algorithm'].upper()} {env['residual']} residual trained on {cfg['task']} ({which} model)"
        ),
        "trained_on": {
            "env_id": ENV_IDS[cfg["task"]],
            "kwargs": env,
            "algorithm": cfg["algorithm"],
            "model": which,
            **state,
            "config": cfg,
            **_provenance(cfg, run_info),
        },
        "onnx_sha256": hashlib.sha256(data).hexdigest(),
    }
    side = out.with_suffix(".json")
    write_atomic(side, json.dumps(sidecar, indent=1, sort_keys=True) + "\n")
    return out, side
