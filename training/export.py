"""Export a trained run as a leaderboard submission: ``NAME.onnx`` plus ``NAME.json``.

ONNX (opset 17): one input ``obs`` (float32, [batch, obs_dim]), one output ``action``
(float32, [batch, act_dim]): the policy's deterministic action in the env's Box(-1, 1)
units (PPO: the Gaussian's mean, unclipped, the scorer clips; SAC: tanh of the mean).
``VecNormalize``'s observation normalisation is folded in front of the network:
``clip((obs - mean) / sqrt(var + eps), -clip_obs, clip_obs)``. The graph is written node
by node from the policy's weights (``Gemm`` and the activation per layer), so it holds
nothing but the arithmetic of the policy.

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
from cheetah3_gym.training.config import ConfigError, read_toml
from cheetah3_gym.training.environment import ENV_IDS, MULTI, evaluation_tasks, submission_env_kwargs
from cheetah3_gym.training.trainer import list_checkpoints, model_class

FORMAT = "cheetah3-policy/1"
OPSET = 17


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


def _layers(model, algorithm: str):
    """[(weight, bias, activation or None)] of the deterministic actor, input first, and the
    output nonlinearity (None or 'tanh')."""
    import torch.nn as nn

    if algorithm == "ppo":
        seq, head, out_act = model.policy.mlp_extractor.policy_net, model.policy.action_net, None
    else:
        actor = model.policy.actor
        seq, head, out_act = actor.latent_pi, actor.mu, "tanh"
    names = {nn.Tanh: "tanh", nn.ReLU: "relu", nn.ELU: "elu", nn.Identity: None}
    layers: list[list] = []
    for m in seq:
        if isinstance(m, nn.Linear):
            layers.append([m.weight.detach().numpy(), m.bias.detach().numpy(), None])
        elif type(m) in names:
            if not layers:
                raise ValueError(f"activation {m} before any linear layer")
            if isinstance(m, nn.ELU) and m.alpha != 1.0:
                raise ValueError(f"ELU with alpha {m.alpha}: expected 1.0")
            layers[-1][2] = names[type(m)]
        else:
            raise ValueError(f"cannot export layer {m!r}: expected Linear, Tanh, ReLU or ELU")
    layers.append([head.weight.detach().numpy(), head.bias.detach().numpy(), None])
    return [tuple(x) for x in layers], out_act


def build_onnx(model, norm, algorithm: str):
    """The ONNX model of the deterministic policy with the normalisation folded in."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    obs_dim = int(model.observation_space.shape[0])
    act_dim = int(model.action_space.shape[0])
    inits, nodes = [], []

    def const(name, arr):
        inits.append(numpy_helper.from_array(np.asarray(arr, dtype=np.float32), name))
        return name

    x = "obs"
    if norm is not None and norm.norm_obs:
        mean = norm.obs_rms.mean
        std = np.sqrt(norm.obs_rms.var + norm.epsilon)
        nodes.append(helper.make_node("Sub", [x, const("obs_mean", mean)], ["obs_centred"]))
        nodes.append(helper.make_node("Div", ["obs_centred", const("obs_std", std)], ["obs_scaled"]))
        c = float(norm.clip_obs)
        nodes.append(
            helper.make_node(
                "Clip", ["obs_scaled", const("clip_low", -c), const("clip_high", c)], ["obs_normalized"]
            )
        )
        x = "obs_normalized"
    layers, out_act = _layers(model, algorithm)
    ops = {"tanh": "Tanh", "relu": "Relu", "elu": "Elu"}
    for i, (w, b, act) in enumerate(layers):
        last = i == len(layers) - 1
        y = f"dense{i}"
        nodes.append(helper.make_node("Gemm", [x, const(f"w{i}", w), const(f"b{i}", b)], [y], transB=1))
        x = y
        a = act if not last else out_act
        if a is not None:
            z = f"{ops[a].lower()}{i}"
            nodes.append(helper.make_node(ops[a], [x], [z]))
            x = z
    nodes.append(helper.make_node("Identity", [x], ["action"]))
    graph = helper.make_graph(
        nodes,
        "cheetah3_residual_policy",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", obs_dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", act_dim])],
        initializer=inits,
    )
    m = helper.make_model(
        graph, opset_imports=[helper.make_opsetid("", OPSET)], producer_name="cheetah3-gym training.export"
    )
    m.ir_version = 8
    onnx.checker.check_model(m)
    return m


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
