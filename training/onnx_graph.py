"""The ONNX graph of a trained policy: what ``cheetah3 export`` writes and what the trainer's
evaluations run (``training.trainer.Trainer.evaluation_policy``), so that both are the same
bytes for the same model.

ONNX (opset 17): one input ``obs`` (float32, [batch, obs_dim]), one output ``action``
(float32, [batch, act_dim]): the policy's deterministic action in the env's Box(-1, 1)
units (PPO: the Gaussian's mean, unclipped, the scorer clips; SAC: tanh of the mean).
``VecNormalize``'s observation normalisation is folded in front of the network:
``clip((obs - mean) / sqrt(var + eps), -clip_obs, clip_obs)``. The graph is written node
by node from the policy's weights (``Gemm`` and the activation per layer), so it holds
nothing but the arithmetic of the policy.
"""

from __future__ import annotations

import numpy as np

OPSET = 17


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
