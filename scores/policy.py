"""Code-free policy submissions: an ONNX graph plus a JSON sidecar, validated before use.

A learned submission is two files with one stem in one folder:

* ``NAME.onnx``: one input named ``obs`` (float32, shape ``[batch, obs_dim]``, batch
  dynamic or 1) and one output named ``action`` (float32, ``[batch, action_dim]``): the
  residual action in ``Box(-1, 1)`` units. Observation normalisation is folded into the
  graph, or described in the sidecar.
* ``NAME.json``, the sidecar::

    {"format": "cheetah3-policy/1",
     "residual": "forces" | "footholds" | "joint_torques" | "gait_timing",  # the protocol's
     "residual_scale": 1.0,
     "env_kwargs": {...},                 # controller keywords the protocol allows (gait, ...)
     "obs_dim": 107, "action_dim": 12,
     "observation_normalization": null | {"mean": [...], "var": [...],
                                          "clip_obs": 10.0, "epsilon": 1e-8},
     "author": "...", "description": "...",
     "trained_on": {"env_id": "...", "kwargs": {...}},   # informational
     "onnx_sha256": "<hex of NAME.onnx>"}

Running an ONNX graph executes no Python; pickles, stable-baselines3 ``.zip`` files,
``torch`` checkpoints and the like would, so they are refused with a message that says
how to export (``cheetah3 export RUN_DIR --out POLICY.onnx``). Everything is checked before
any episode runs: file size, the sidecar's keys and values (against the protocol and the
environment's spaces), the file's hash, the graph (``onnx.checker``, opset, standard
operators only, no external data), the input and output names, dtypes and shapes, and
one run on a zero observation. At run time the scorer feeds the env's float64 observation
(normalised in float64 as stable-baselines3's ``VecNormalize`` does, when the sidecar
describes it) cast to float32, and clips the action to the action space's bounds (as
stable-baselines3 does); a non-finite action fails that episode (``scores.evaluate``).

Nothing a submitter wrote is trusted:

* both files are read once, as regular files with a capped read (``scores.safety``); the
  graph's bytes are hashed, checked and kept on the :class:`Submission`, and those very
  bytes go to every worker (a file swapped after validation changes nothing);
* the sidecar's JSON is nested at most ``scores.safety.MAX_JSON_DEPTH`` levels, its text
  encodes as UTF-8, and control characters are stripped from its strings, as from every
  error message that quotes the graph (:class:`SubmissionError` cleans its text);
* the static checks above run in this process (their memory is bounded by
  :data:`MAX_ONNX_BYTES`); onnxruntime only ever runs the graph in a child process with a
  capped address space and a time budget per call (``scores.sandbox``), during
  validation as during episodes: a graph that asks for more memory than the protocol's
  ``limits.policy_memory_mib`` is refused, one that hangs is killed.

The budget costs one pipe round trip per policy call (``benchmarks/bench_sandbox.py``).
Measured on the 2-core development machine with ``scores/entries/treadmill_ppo_footholds.onnx``
while other jobs held both cores (load average 5-6): 150 µs of CPU per call (60 in the
scorer, 90 in the policy's process) against 22 µs for an in-process session, and 0.3-0.4 ms
of wall per call in a tight loop against 0.06. Inside an episode the scorer blocks on each
call after a ~20 ms environment step, and on oversubscribed cores it then waits for its
turn: 3.5-5.7 ms per call, a smoke treadmill episode of 275 calls taking 5.5-8.6 s against
5.5-6.5 s in process. On a core with nothing else to run, the round trip is 35 µs. The
actions are bit-identical to an in-process session's (same bytes, same float32 input,
same session options; the benchmark checks them).
"""

from __future__ import annotations

import hashlib
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from cheetah3_gym.scores.safety import clean_json, clean_text, load_json, read_regular_file

POLICY_FORMAT = "cheetah3-policy/1"
MAX_ONNX_BYTES = 64 * 1024 * 1024
"""Largest ONNX file accepted (a residual MLP is well under 1 MiB)."""
MAX_SIDECAR_BYTES = 1024 * 1024
MIN_OPSET = 7
EXPORT_HINT = (
    "export the trained policy to ONNX with `cheetah3 export RUN_DIR --out POLICY.onnx`, "
    "which writes POLICY.onnx and its sidecar POLICY.json"
)
CODE_RUNNING_SUFFIXES = {
    ".zip": "a stable-baselines3 model archive (it holds pickled objects)",
    ".pkl": "a pickle",
    ".pickle": "a pickle",
    ".joblib": "a joblib pickle",
    ".pt": "a torch checkpoint (pickle-based)",
    ".pth": "a torch checkpoint (pickle-based)",
    ".ckpt": "a checkpoint (pickle-based)",
    ".npy": "a numpy array file (may hold pickles)",
    ".npz": "a numpy archive (may hold pickles)",
    ".py": "Python source",
    ".dill": "a dill pickle",
    ".cloudpickle": "a cloudpickle",
    ".h5": "a Keras/HDF5 model",
    ".keras": "a Keras model",
    ".safetensors": "weights without a graph",
    ".pb": "a TensorFlow graph",
    ".tflite": "a TensorFlow Lite model",
}
SIDECAR_KEYS = {
    "format",
    "residual",
    "residual_scale",
    "env_kwargs",
    "obs_dim",
    "action_dim",
    "observation_normalization",
    "author",
    "description",
    "trained_on",
    "onnx_sha256",
}
_SHA256 = re.compile(r"^[0-9a-f]{64}$")


class SubmissionError(ValueError):
    """A submission that cannot be scored, with what was expected. Its text is cleaned of
    control characters (it quotes file names, sidecar text and ONNX error messages)."""

    def __init__(self, message: str):
        super().__init__(clean_text(str(message)))


def sha256_file(path: str | Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def refuse_code_files(path: Path) -> None:
    """Refuse every file kind but ``.onnx`` with a message on how to export."""
    suffix = path.suffix.lower()
    if suffix == ".onnx":
        return
    kind = CODE_RUNNING_SUFFIXES.get(suffix)
    if kind is not None:
        raise SubmissionError(
            f"{path}: {kind} is refused: loading it could run code. Submissions are "
            f"code-free ONNX files: {EXPORT_HINT}"
        )
    raise SubmissionError(
        f"{path}: expected an ONNX policy (NAME.onnx with a NAME.json sidecar) or an "
        f"entry JSON, got a '{suffix or 'file without extension'}': {EXPORT_HINT}"
    )


def _sniff(path: Path, data: bytes) -> None:
    """Refuse files that are a pickle or a zip archive whatever their name."""
    head = data[:4]
    if head[:2] in (b"PK",) and head[2:4] in (b"\x03\x04", b"\x05\x06"):
        raise SubmissionError(
            f"{path}: the file is a zip archive (a stable-baselines3 or torch file?), not "
            f"an ONNX graph: {EXPORT_HINT}"
        )
    if head[:1] == b"\x80" and head[1:2] in (b"\x02", b"\x03", b"\x04", b"\x05"):
        raise SubmissionError(f"{path}: the file is a pickle, not an ONNX graph: {EXPORT_HINT}")


@dataclass(frozen=True)
class Sidecar:
    residual: str
    residual_scale: float
    env_kwargs: dict[str, Any]
    obs_dim: int
    action_dim: int
    normalization: dict[str, Any] | None
    author: str
    description: str
    trained_on: dict[str, Any]
    onnx_sha256: str
    data: dict[str, Any]


def _fail(path: Path, msg: str):
    raise SubmissionError(f"{path}: {msg}")


def _show(value: Any, limit: int = 80) -> str:
    """``repr(value)``, cut to ``limit`` characters (a sidecar's values can be megabytes)."""
    try:
        r = repr(value)
    except ValueError:  # an int too long to print
        r = f"<{type(value).__name__}>"
    return r if len(r) <= limit else r[: limit - 3] + "..."


def _finite(x: Any) -> bool:
    """Whether ``x`` is a finite int or float (not a bool; an int too large for a float is not)."""
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        return False
    try:
        return math.isfinite(x)
    except OverflowError:
        return False


def load_sidecar(path: Path, protocol) -> Sidecar:
    """Read and validate ``path`` (the sidecar JSON) against ``protocol``."""
    if not path.exists():
        _fail(
            path,
            "missing sidecar: an ONNX policy comes with NAME.json beside NAME.onnx (format "
            f"{_show(POLICY_FORMAT)}); {EXPORT_HINT}",
        )
    try:
        d = load_json(read_regular_file(path, MAX_SIDECAR_BYTES, "sidecar"), f"{path}: sidecar")
    except ValueError as e:
        raise SubmissionError(str(e)) from None
    if not isinstance(d, dict):
        _fail(path, f"sidecar holds a {type(d).__name__}: expected a JSON object")
    d = clean_json(d)  # no terminal control characters reach the terminal, the store or a page
    if d.get("format") != POLICY_FORMAT:
        _fail(path, f"format = {_show(d.get('format'))}: expected {_show(POLICY_FORMAT)}")
    missing, unknown = sorted(SIDECAR_KEYS - set(d)), sorted(set(d) - SIDECAR_KEYS)
    if missing:
        _fail(path, f"sidecar misses keys {missing}")
    if unknown:
        _fail(
            path,
            f"sidecar has unknown keys {_show(unknown, 200)}: expected names from {sorted(SIDECAR_KEYS)}",
        )
    residual = d["residual"]
    if residual not in protocol.residual_modes:
        _fail(path, f"residual = {_show(residual)}: expected one of {list(protocol.residual_modes)}")
    scale = d["residual_scale"]
    if not (_finite(scale) and 0 < scale <= protocol.residual_scale_max):
        _fail(
            path,
            f"residual_scale = {_show(scale)}: expected a number in (0, {protocol.residual_scale_max:g}]",
        )
    env_kwargs = d["env_kwargs"]
    if not isinstance(env_kwargs, dict):
        _fail(path, f"env_kwargs = {_show(env_kwargs)}: expected an object of controller keywords")
    for key in ("residual", "residual_scale", "policy_rate"):
        if key in env_kwargs:
            _fail(
                path,
                f"env_kwargs sets {_show(key)}: give residual and residual_scale at the sidecar's top "
                "level; the policy rate is the protocol's",
            )
    try:
        protocol.check_entry_kwargs(env_kwargs, where="env_kwargs")
    except ValueError as e:
        _fail(path, str(e))
    for key in ("obs_dim", "action_dim"):
        v = d[key]
        if isinstance(v, bool) or not isinstance(v, int) or not 1 <= v <= 1 << 20:
            _fail(path, f"{key} = {_show(v)}: expected a positive int")
    norm = d["observation_normalization"]
    if norm is not None:
        if not isinstance(norm, dict) or set(norm) != {"mean", "var", "clip_obs", "epsilon"}:
            _fail(
                path,
                "observation_normalization: expected null or an object with keys clip_obs, epsilon, "
                f"mean, var, got {_show(norm, 200)}",
            )
        for key in ("mean", "var"):
            arr = norm[key]
            if not isinstance(arr, list) or len(arr) != d["obs_dim"] or not all(_finite(x) for x in arr):
                _fail(
                    path, f"observation_normalization.{key}: expected {d['obs_dim']} finite numbers (obs_dim)"
                )
        if any(x < 0 for x in norm["var"]):
            _fail(path, "observation_normalization.var: expected variances >= 0")
        for key in ("clip_obs", "epsilon"):
            v = norm[key]
            if not (_finite(v) and v > 0):
                _fail(path, f"observation_normalization.{key} = {_show(v)}: expected a positive number")
    if not isinstance(d["author"], str):
        _fail(path, f"author = {_show(d['author'])}: expected a string")
    if not isinstance(d["description"], str) or not d["description"].strip():
        _fail(path, f"description = {_show(d['description'])}: expected a non-empty string")
    if not isinstance(d["trained_on"], dict):
        _fail(path, f"trained_on = {_show(d['trained_on'])}: expected an object (env_id, kwargs)")
    digest = d["onnx_sha256"]
    if not isinstance(digest, str) or not _SHA256.match(digest):
        _fail(path, f"onnx_sha256 = {_show(digest)}: expected 64 lowercase hex digits")
    return Sidecar(
        residual=residual,
        residual_scale=float(scale),
        env_kwargs=dict(env_kwargs),
        obs_dim=d["obs_dim"],
        action_dim=d["action_dim"],
        normalization=norm,
        author=d["author"],
        description=d["description"],
        trained_on=d["trained_on"],
        onnx_sha256=digest,
        data=d,
    )


def _dims(value_info) -> list:
    t = value_info.type
    if not t.HasField("tensor_type"):
        return []
    return [
        d.dim_value if d.HasField("dim_value") else (d.dim_param or None) for d in t.tensor_type.shape.dim
    ]


def check_onnx_model(path: Path, data: bytes, obs_dim: int, action_dim: int) -> None:
    """Check the graph ``data`` (the bytes of ``path``) before any session is made (module
    docstring)."""
    import onnx
    from onnx import TensorProto

    size = len(data)
    if size > MAX_ONNX_BYTES:
        _fail(path, f"{size} bytes: expected an ONNX file of at most {MAX_ONNX_BYTES} bytes")
    if size == 0:
        _fail(path, "empty file: expected an ONNX graph")
    try:
        model = onnx.load_model_from_string(data)
    except Exception as e:  # protobuf decode errors have no common public type
        _fail(path, f"not a readable ONNX model ({type(e).__name__}: {e}); {EXPORT_HINT}")
    for init in model.graph.initializer:
        if init.data_location == TensorProto.EXTERNAL:
            _fail(
                path,
                f"initializer {init.name!r} keeps its data in an external file: expected one "
                "self-contained .onnx file",
            )
    try:
        onnx.checker.check_model(model)
    except Exception as e:
        _fail(path, f"the ONNX checker refuses the graph: {e}")
    max_opset = onnx.defs.onnx_opset_version()
    opsets = {o.domain or "ai.onnx": o.version for o in model.opset_import}
    for domain, version in opsets.items():
        if domain != "ai.onnx":
            _fail(
                path, f"opset domain {domain!r}: expected only the standard ONNX operators (domain ai.onnx)"
            )
        if not MIN_OPSET <= version <= max_opset:
            _fail(path, f"opset {version}: expected an opset in [{MIN_OPSET}, {max_opset}]")
    if "ai.onnx" not in opsets:
        _fail(path, "no standard opset imported: expected the ai.onnx domain")
    for node in model.graph.node:
        if node.domain not in ("", "ai.onnx"):
            _fail(
                path,
                f"node {node.name or node.op_type!r} uses operator domain {node.domain!r}: expected "
                "standard ONNX operators only",
            )
    init_names = {i.name for i in model.graph.initializer}
    inputs = [i for i in model.graph.input if i.name not in init_names]
    outputs = list(model.graph.output)
    if [i.name for i in inputs] != ["obs"]:
        _fail(path, f"graph inputs {[i.name for i in inputs]}: expected exactly one input named 'obs'")
    if [o.name for o in outputs] != ["action"]:
        _fail(path, f"graph outputs {[o.name for o in outputs]}: expected exactly one output named 'action'")
    for vi, name, dim in ((inputs[0], "obs", obs_dim), (outputs[0], "action", action_dim)):
        elem = vi.type.tensor_type.elem_type
        if elem != TensorProto.FLOAT:
            _fail(
                path, f"{name} has element type {TensorProto.DataType.Name(elem)}: expected FLOAT (float32)"
            )
        dims = _dims(vi)
        if len(dims) != 2:
            _fail(path, f"{name} has shape {dims}: expected [batch, {dim}] (rank 2)")
        if isinstance(dims[0], int) and dims[0] not in (0, 1):
            _fail(path, f"{name} has batch dimension {dims[0]}: expected a dynamic batch or 1")
        if dims[1] != dim:
            _fail(
                path,
                f"{name} has shape {dims}: expected [batch, {dim}] (the environment's "
                f"{'observation' if name == 'obs' else 'action'} size)",
            )


class OnnxPolicy:
    """A validated ONNX residual policy, run in a child process (``scores.sandbox``):
    ``policy(obs_float64, timeout, wall_s) -> action`` (float64, in the action space's
    bounds, or non-finite values passed through for the caller to refuse). A call past
    ``timeout`` seconds of the process's CPU time, or past ``wall_s`` of wall time, raises
    ``scores.sandbox.PolicyTimeout`` and kills the process (:meth:`alive` turns false); a
    failing graph raises ``scores.sandbox.PolicyError``."""

    def __init__(
        self,
        model: bytes,
        normalization: dict[str, Any] | None,
        name: str = "policy",
        *,
        obs_dim: int,
        action_dim: int,
        memory_mib: int,
        call_s: float,
    ):
        from cheetah3_gym.scores.sandbox import PolicyError, PolicyProcess

        self.name, self.call_s = name, float(call_s)
        try:
            self.process = PolicyProcess(model, obs_dim=obs_dim, action_dim=action_dim, memory_mib=memory_mib)
        except PolicyError as e:
            raise SubmissionError(f"{name}: {e}") from None
        norm = normalization
        if norm is not None:
            self._mean = np.asarray(norm["mean"], dtype=np.float64)
            self._std = np.sqrt(np.asarray(norm["var"], dtype=np.float64) + float(norm["epsilon"]))
            self._clip = float(norm["clip_obs"])
        else:
            self._mean = None
        self._low = -1.0
        self._high = 1.0

    def alive(self) -> bool:
        return self.process.alive()

    def close(self) -> None:
        self.process.close()

    def set_bounds(self, low: np.ndarray, high: np.ndarray) -> None:
        self._low, self._high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)

    def raw(self, obs: np.ndarray, timeout: float | None = None, wall_s: float | None = None) -> np.ndarray:
        """The graph's output for one float64 observation (shape (action_dim,), float32),
        within ``timeout`` seconds of the policy process's CPU time (default: the per-call
        budget) and ``wall_s`` of wall time (``scores.sandbox.PolicyProcess.run``)."""
        x = np.asarray(obs, dtype=np.float64)
        if self._mean is not None:
            x = np.clip((x - self._mean) / self._std, -self._clip, self._clip)
        out = self.process.run(
            x.astype(np.float32).reshape(1, -1), self.call_s if timeout is None else timeout, wall_s
        )
        return np.asarray(out).reshape(-1)

    def __call__(
        self, obs: np.ndarray, timeout: float | None = None, wall_s: float | None = None
    ) -> np.ndarray:
        return _bounded(self.raw(obs, timeout, wall_s), self._low, self._high)


def _bounded(raw: np.ndarray, low: np.ndarray, high: np.ndarray) -> np.ndarray:
    """A graph's float32 action in float64, clipped to the action space's bounds; one with a
    non-finite value passes through unclipped, for the caller to fail the episode."""
    a = raw.astype(np.float64)
    return np.clip(a, low, high) if np.isfinite(a).all() else a


class InProcessPolicy:
    """A graph this process made itself (the trainer's own policy, never a submission),
    run in this process the way :class:`OnnxPolicy` runs a submission: each observation
    cast to float32 as one row (batch 1), the scorer's session options
    (``scores.sandbox.session_options``), the action clipped in float64 to the action
    space's bounds. For the same graph bytes and observations it gives :class:`OnnxPolicy`'s
    actions bit for bit, so a training evaluation through it runs the episodes the scorer
    runs for the exported policy (``training.trainer``). ``policy(obs_batch) -> actions``
    takes ``(n, obs_dim)`` float64 observations (no normalisation here: the graph holds
    it, as an exported graph does)."""

    def __init__(self, model: bytes, low: np.ndarray, high: np.ndarray):
        import onnxruntime as ort

        from cheetah3_gym.scores.sandbox import PROVIDERS, session_options

        ort.set_default_logger_severity(4)
        self.sha256 = hashlib.sha256(model).hexdigest()
        self._session = ort.InferenceSession(model, sess_options=session_options(ort), providers=PROVIDERS)
        self._low, self._high = np.asarray(low, dtype=np.float64), np.asarray(high, dtype=np.float64)

    def __call__(self, obs: np.ndarray) -> np.ndarray:
        x = np.asarray(obs, dtype=np.float64)
        out = np.empty((x.shape[0], self._low.shape[0]))
        run = self._session.run
        for i in range(x.shape[0]):
            a = run(["action"], {"obs": x[i].astype(np.float32).reshape(1, -1)})[0].reshape(-1)
            out[i] = _bounded(a, self._low, self._high)
        return out


@dataclass(frozen=True)
class Submission:
    """A validated ONNX submission: its files, hash and the keywords it runs with."""

    onnx_path: Path
    sidecar_path: Path
    sidecar: Sidecar
    sha256: str
    onnx_bytes: bytes = field(default=b"", repr=False, compare=False)
    """The graph as read, hashed and validated: what every worker runs."""
    limits: Any = field(default=None, repr=False, compare=False)
    """The protocol's :class:`scores.protocol.Limits` it was validated under."""

    @property
    def env_kwargs(self) -> dict[str, Any]:
        return {
            **self.sidecar.env_kwargs,
            "residual": self.sidecar.residual,
            "residual_scale": self.sidecar.residual_scale,
        }

    def make_policy(self) -> OnnxPolicy:
        """The policy in its own process, under the protocol's limits."""
        from cheetah3_gym.scores.protocol import Limits

        limits = self.limits or Limits()
        return OnnxPolicy(
            self.onnx_bytes,
            self.sidecar.normalization,
            str(self.onnx_path),
            obs_dim=self.sidecar.obs_dim,
            action_dim=self.sidecar.action_dim,
            memory_mib=limits.policy_memory_mib,
            call_s=limits.policy_call_s,
        )


def expected_dims(protocol, env_kwargs: dict[str, Any]) -> tuple[int, int]:
    """(obs_dim, action_dim) of the protocol's environments with these keywords (with the
    task's one-hot, one value per task, under a protocol with ``observe_task``)."""
    from cheetah3_gym.envs.base import OBSERVATION_BLOCKS

    action_dim = 0 if env_kwargs.get("residual") is None else 12
    one_hot = len(protocol.tasks) if protocol.observe_task else 0
    return sum(n for _, n, _ in OBSERVATION_BLOCKS) + action_dim + one_hot, action_dim


def load_submission(path: str | Path, protocol) -> Submission:
    """Validate an ONNX submission and its sidecar against ``protocol`` (module docstring)
    without running any episode; raise :class:`SubmissionError` naming what is wrong."""
    from cheetah3_gym.scores.protocol import Limits

    path = Path(path)
    refuse_code_files(path)
    if not path.exists():
        _fail(path, "no such file")
    try:
        data = read_regular_file(path, MAX_ONNX_BYTES, "ONNX file")
    except ValueError as e:
        raise SubmissionError(str(e)) from None
    _sniff(path, data)
    sidecar_path = path.with_suffix(".json")
    sidecar = load_sidecar(sidecar_path, protocol)
    digest = hashlib.sha256(data).hexdigest()
    if digest != sidecar.onnx_sha256:
        _fail(
            path,
            f"SHA-256 {digest} does not match the sidecar's onnx_sha256 {sidecar.onnx_sha256}: "
            "the sidecar belongs to another export",
        )
    limits = getattr(protocol, "limits", None) or Limits()
    sub = Submission(path, sidecar_path, sidecar, digest, data, limits)
    obs_dim, action_dim = expected_dims(protocol, sub.env_kwargs)
    if sidecar.obs_dim != obs_dim:
        one_hot = (
            f" ({obs_dim - len(protocol.tasks)} and the task's one-hot of {len(protocol.tasks)}: protocol "
            f"{protocol.name!r} observes the task)"
            if protocol.observe_task
            else ""
        )
        _fail(
            sidecar_path,
            f"obs_dim = {sidecar.obs_dim}: the environment's observation has {obs_dim} values{one_hot}",
        )
    if sidecar.action_dim != action_dim:
        _fail(
            sidecar_path,
            f"action_dim = {sidecar.action_dim}: residual={sidecar.residual!r} takes {action_dim} values",
        )
    check_onnx_model(path, data, obs_dim, action_dim)
    from cheetah3_gym.scores.sandbox import PolicyError, PolicyMemoryError, PolicyProcess, PolicyTimeout

    try:
        PolicyProcess(
            data, obs_dim=obs_dim, action_dim=action_dim, memory_mib=limits.policy_memory_mib, validate=True
        ).close()
    except PolicyMemoryError as e:
        _fail(
            path,
            f"{e}: the graph needs more memory than the {limits.policy_memory_mib} MiB a policy's "
            "process may use (protocol limits.policy_memory_mib)",
        )
    except PolicyTimeout:
        _fail(path, "onnxruntime took too long to load the graph and run it once on a zero observation")
    except PolicyError as e:
        _fail(path, str(e))
    return sub
