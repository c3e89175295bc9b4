"""Code-free submissions: every refused kind with its message, and what passes."""

import json
import pickle
import zipfile

import numpy as np
import pytest
from scores_helpers import ACT_DIM, OBS_DIM, onnx_model, write_policy

from cheetah3_gym.scores.entries import load_entry
from cheetah3_gym.scores.policy import SubmissionError, load_submission
from cheetah3_gym.scores.protocol import load_protocol

pytest.importorskip("onnx")
pytest.importorskip("onnxruntime")


@pytest.fixture(scope="module")
def protocol():
    return load_protocol("smoke")


def test_a_valid_submission_loads_and_runs(tmp_path, protocol):
    w = np.zeros((OBS_DIM, ACT_DIM))
    w[0, 0] = 1.0
    path = write_policy(
        tmp_path,
        model=onnx_model(w, np.full(ACT_DIM, 0.5)),
        sidecar_over={"env_kwargs": {"gait": "trot"}, "residual_scale": 0.5},
    )
    entry = load_entry(path, protocol)
    assert entry.kind == "onnx" and entry.name == "policy"
    assert entry.env_kwargs == {"gait": "trot", "residual": "forces", "residual_scale": 0.5}
    pol = entry.submission.make_policy()
    obs = np.zeros(OBS_DIM)
    obs[0] = 3.0
    a = pol(obs)
    assert a.shape == (ACT_DIM,) and a[0] == 1.0 and a[1] == 0.5  # clipped to Box(-1, 1)


def test_sidecar_normalisation_is_applied(tmp_path, protocol):
    w = np.zeros((OBS_DIM, ACT_DIM))
    w[5, 0] = 1.0
    norm = {"mean": [2.0] * OBS_DIM, "var": [4.0] * OBS_DIM, "clip_obs": 10.0, "epsilon": 0.0 + 1e-8}
    path = write_policy(tmp_path, model=onnx_model(w), sidecar_over={"observation_normalization": norm})
    pol = load_submission(path, protocol).make_policy()
    obs = np.zeros(OBS_DIM)
    obs[5] = 3.0
    assert pol.raw(obs)[0] == pytest.approx((3.0 - 2.0) / 2.0, rel=1e-6)


@pytest.mark.parametrize(
    "suffix, kind",
    [
        (".zip", "stable-baselines3 model archive"),
        (".pkl", "a pickle"),
        (".pt", "torch checkpoint"),
        (".pth", "torch checkpoint"),
        (".pickle", "a pickle"),
        (".joblib", "joblib"),
        (".npz", "numpy"),
    ],
)
def test_code_running_files_are_refused_with_how_to_export(tmp_path, protocol, suffix, kind):
    path = tmp_path / f"model{suffix}"
    path.write_bytes(pickle.dumps({"x": 1}))
    with pytest.raises(SubmissionError, match=f"{kind}.*refused.*cheetah3 export RUN_DIR --out POLICY.onnx"):
        load_entry(path, protocol)


def test_disguised_pickles_and_zips_are_refused(tmp_path, protocol):
    p = tmp_path / "sneaky.onnx"
    p.write_bytes(pickle.dumps(object, protocol=4))
    with pytest.raises(SubmissionError, match="is a pickle, not an ONNX graph.*cheetah3 export"):
        load_submission(p, protocol)
    z = tmp_path / "sb3.onnx"
    with zipfile.ZipFile(z, "w") as f:
        f.writestr("data", "{}")
    with pytest.raises(SubmissionError, match="is a zip archive.*cheetah3 export"):
        load_submission(z, protocol)


def test_other_suffixes_are_refused(tmp_path, protocol):
    p = tmp_path / "policy.bin"
    p.write_bytes(b"\0" * 10)
    with pytest.raises(SubmissionError, match="expected an ONNX policy.*got a '.bin'"):
        load_entry(p, protocol)


@pytest.mark.parametrize(
    "model_kw, message",
    [
        (dict(out_dim=11), r"action has shape \['batch', 11\]: expected \[batch, 12\]"),
        (dict(in_dim=95), r"obs has shape \['batch', 95\]: expected \[batch, 107\]"),
        (
            dict(in_name="observation"),
            r"graph inputs \['observation'\]: expected exactly one input named 'obs'",
        ),
        (dict(out_name="act"), r"graph outputs \['act'\]: expected exactly one output named 'action'"),
        (dict(elem="double"), "obs has element type DOUBLE: expected FLOAT"),
        (dict(batch=4), "obs has batch dimension 4: expected a dynamic batch or 1"),
        (dict(opset=6), r"opset 6: expected an opset in \[7, "),
        (dict(domain_op="Evil"), "domain 'com.example'"),
    ],
)
def test_wrong_graphs_are_refused_before_any_episode(tmp_path, protocol, model_kw, message):
    from onnx import TensorProto

    if model_kw.get("elem") == "double":
        model_kw["elem"] = TensorProto.DOUBLE
    sc = {}
    if "out_dim" in model_kw:
        sc["action_dim"] = 12
    path = write_policy(tmp_path, model=onnx_model(**model_kw), sidecar_over=sc)
    with pytest.raises(SubmissionError, match=message):
        load_submission(path, protocol)


def test_a_graph_whose_runtime_shape_is_wrong_is_refused(tmp_path, protocol):
    """Declared [batch, 12] but computes 11 values: caught by the probe run."""
    import onnx

    model = onnx_model(out_dim=11)
    model.graph.output[0].type.tensor_type.shape.dim[1].dim_value = 12
    path = write_policy(tmp_path, model=model)
    with pytest.raises(
        SubmissionError, match=r"returns float32 of shape \(1, 11\): expected float32 of shape \(1, 12\)"
    ):
        load_submission(path, protocol)
    assert onnx  # (imported for the model edit above)


@pytest.mark.parametrize(
    "over, message",
    [
        ({"residual": "wings"}, "residual = 'wings': expected one of"),
        ({"residual_scale": 0}, r"residual_scale = 0: expected a number in \(0, 10\]"),
        ({"env_kwargs": {"sensor_noise": False}}, "keyword 'sensor_noise' is not one an entry may set"),
        ({"env_kwargs": {"residual": "forces"}}, "env_kwargs sets 'residual'"),
        ({"obs_dim": 95}, "obs_dim = 95: the environment's observation has 107 values"),
        ({"action_dim": 8}, "action_dim = 8: residual='forces' takes 12 values"),
        ({"format": "sb3"}, "format = 'sb3': expected 'cheetah3-policy/1'"),
        ({"onnx_sha256": "0" * 64}, "does not match the sidecar's onnx_sha256"),
        (
            {
                "observation_normalization": {
                    "mean": [0.0] * 3,
                    "var": [1.0] * 3,
                    "clip_obs": 10.0,
                    "epsilon": 1e-8,
                }
            },
            r"observation_normalization.mean: expected 107 finite numbers",
        ),
        ({"author": None}, "author = None: expected a string"),
        ({"description": " "}, "description = ' ': expected a non-empty string"),
        ({"colour": "red"}, r"unknown keys \['colour'\]"),
    ],
)
def test_bad_sidecars_are_refused(tmp_path, protocol, over, message):
    path = write_policy(tmp_path, sidecar_over=over)
    with pytest.raises(SubmissionError, match=message):
        load_submission(path, protocol)


def test_missing_sidecar_and_oversized_files(tmp_path, protocol, monkeypatch):
    path = write_policy(tmp_path)
    path.with_suffix(".json").unlink()
    with pytest.raises(SubmissionError, match="missing sidecar.*NAME.json beside NAME.onnx"):
        load_submission(path, protocol)
    path = write_policy(tmp_path, name="big")
    import cheetah3_gym.scores.policy as sp

    monkeypatch.setattr(sp, "MAX_ONNX_BYTES", 100)
    with pytest.raises(SubmissionError, match="ONNX file of [0-9]+ bytes: expected at most 100"):
        load_submission(path, protocol)


def test_garbage_onnx_and_external_data(tmp_path, protocol):
    path = write_policy(tmp_path, raw=b"this is not protobuf at all" * 3)
    with pytest.raises(SubmissionError, match="not a readable ONNX model|ONNX checker refuses"):
        load_submission(path, protocol)
    from onnx import TensorProto

    model = onnx_model()
    w = model.graph.initializer[0]
    w.ClearField("raw_data")
    w.data_location = TensorProto.EXTERNAL
    entry = w.external_data.add()
    entry.key, entry.value = "location", "../../etc/passwd"
    path = write_policy(tmp_path, name="ext", model=model)
    with pytest.raises(SubmissionError, match="keeps its data in an external file"):
        load_submission(path, protocol)


def test_controller_entries(tmp_path, protocol):
    e = load_entry("qp", protocol)
    assert e.kind == "controller" and e.env_kwargs == {"controller": "qp"}
    for name in ("reference", "ground_truth", "no_contact_detection", "null"):
        assert load_entry(name, protocol).name == name
    bad = tmp_path / "mine.json"
    bad.write_text(
        json.dumps(
            {"format": "cheetah3-entry/1", "name": "mine", "description": "", "env_kwargs": {"stand_s": 0.0}}
        )
    )
    with pytest.raises(ValueError, match="keyword 'stand_s' is not one an entry may set"):
        load_entry(bad, protocol)
    with pytest.raises(ValueError, match="no such entry: expected one of \\[.*'qp'.*\\]"):
        load_entry("pid", protocol)
    side = tmp_path / "p.json"
    side.write_text(json.dumps({"format": "cheetah3-policy/1"}))
    with pytest.raises(ValueError, match="looks like an ONNX policy sidecar"):
        load_entry(side, protocol)
