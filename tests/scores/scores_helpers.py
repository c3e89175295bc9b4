"""Helpers for the scores tests: ONNX policies built with onnx.helper, small protocols."""

from __future__ import annotations

import copy
import hashlib
import json
from pathlib import Path

import numpy as np

OBS_DIM = 107
ACT_DIM = 12


def onnx_model(
    weight: np.ndarray | None = None,
    bias: np.ndarray | None = None,
    *,
    in_name: str = "obs",
    out_name: str = "action",
    in_dim: int = OBS_DIM,
    out_dim: int = ACT_DIM,
    batch="batch",
    elem=None,
    opset: int = 17,
    extra_nodes=(),
    domain_op: str | None = None,
):
    """obs @ W + b as an ONNX model (zeros by default)."""
    from onnx import TensorProto, helper, numpy_helper

    elem = TensorProto.FLOAT if elem is None else elem
    np_dtype = np.float64 if elem == TensorProto.DOUBLE else np.float32
    w = np.zeros((in_dim, out_dim), np_dtype) if weight is None else weight.astype(np_dtype)
    b = np.zeros(out_dim, np_dtype) if bias is None else bias.astype(np_dtype)
    nodes = [
        helper.make_node("MatMul", [in_name, "W"], ["h"]),
        helper.make_node("Add", ["h", "b"], [out_name]),
    ]
    opsets = [helper.make_opsetid("", opset)]
    if domain_op is not None:
        nodes = [
            helper.make_node("MatMul", [in_name, "W"], ["h"]),
            helper.make_node(domain_op, ["h"], ["h2"], domain="com.example"),
            helper.make_node("Add", ["h2", "b"], [out_name]),
        ]
        opsets.append(helper.make_opsetid("com.example", 1))
    graph = helper.make_graph(
        nodes,
        "policy",
        [helper.make_tensor_value_info(in_name, elem, [batch, in_dim])],
        [helper.make_tensor_value_info(out_name, elem, [batch, out_dim])],
        [numpy_helper.from_array(w, "W"), numpy_helper.from_array(b, "b")],
    )
    model = helper.make_model(graph, opset_imports=opsets, producer_name="tests")
    model.ir_version = min(model.ir_version, 9)
    return model


def sidecar(onnx_bytes: bytes, **over) -> dict:
    d = {
        "format": "cheetah3-policy/1",
        "residual": "forces",
        "residual_scale": 1.0,
        "env_kwargs": {},
        "obs_dim": OBS_DIM,
        "action_dim": ACT_DIM,
        "observation_normalization": None,
        "author": "tests",
        "description": "a test policy",
        "trained_on": {"env_id": "Cheetah3/Treadmill-v0", "kwargs": {}},
        "onnx_sha256": hashlib.sha256(onnx_bytes).hexdigest(),
    }
    d.update(over)
    return d


def write_policy(
    folder: Path, name: str = "policy", model=None, sidecar_over: dict | None = None, raw: bytes | None = None
) -> Path:
    """Write NAME.onnx and its sidecar NAME.json; returns the .onnx path."""
    data = raw if raw is not None else (model if model is not None else onnx_model()).SerializeToString()
    path = Path(folder) / f"{name}.onnx"
    path.write_bytes(data)
    path.with_suffix(".json").write_text(json.dumps(sidecar(data, **(sidecar_over or {}))))
    return path


def tiny_protocol_data() -> dict:
    """Two short tasks from the smoke protocol: 2 rope-pull episodes of 2.5 s (the first
    pull at 1 s) and one treadmill episode at one belt speed (2.5 s)."""
    from cheetah3_gym.scores.protocol import load_protocol

    data = copy.deepcopy(load_protocol("smoke").data)
    data["name"] = "tiny"
    rope = next(t for t in data["tasks"] if t["name"] == "rope_pull")
    rope["kwargs"].update(episode_s=2.5, first_pull_s=1.0)
    tread = next(t for t in data["tasks"] if t["name"] == "treadmill")
    tread["kwargs"].update(speeds=[0.5], hold_s=1.0)
    tread["episodes"], tread["seeds"] = 1, [0]
    data["tasks"] = [rope, tread]
    data["bootstrap"]["reps"] = 500
    return data
