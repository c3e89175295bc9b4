"""How far does a policy that does nothing move an evaluation? The null distribution of a
few-episode evaluation (training/RESULTS.md, the task-observed recipe).

Builds residual policies that ignore the observation and output one tiny constant action
(``--magnitude``, in action units: 1e-4 of the footholds mode's 8 cm is 8 µm), one per sign
pattern, exports each as a scorer entry (ONNX graph and sidecar) for a protocol, and scores
each and the reference on the same seeds with the protocol's tasks and keywords. On a
chaotic task such a policy re-draws each episode's outcome, so the spread of these rows
is the noise that a trained policy's evaluation on the same seeds must clear before it
says anything.

    python benchmarks/evaluation_noise.py                      # v2's tasks, seeds 1,000,000-1,000,007
    python benchmarks/evaluation_noise.py --seeds 1000000:1000016 --signs plus,minus --workers 2
    python benchmarks/evaluation_noise.py --seeds 1000000:1000032 --tasks treadmill --signs plus,minus

The default seeds are the training evaluation seeds (``training/configs``: ``eval_seed``),
which selection may use; pass a protocol's public seeds only to score once, and never its
private split. Prints one row per entry: successes and mean score per task, and the mean
of the task means.
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import contextlib  # noqa: E402
import copy  # noqa: E402
import hashlib  # noqa: E402
import io  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import tempfile  # noqa: E402
from pathlib import Path  # noqa: E402

import numpy as np  # noqa: E402

SIGNS = {
    "plus": lambda n: np.ones(n),
    "minus": lambda n: -np.ones(n),
    "alt": lambda n: np.resize([1.0, -1.0], n),
}


def seeds_arg(text: str) -> list[int]:
    if ":" in text:
        a, b = (int(x) for x in text.split(":"))
        if b <= a:
            raise argparse.ArgumentTypeError(f"--seeds {text!r}: expected START:STOP with STOP > START")
        return list(range(a, b))
    return [int(x) for x in text.split(",")]


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            return next(ln.split(":", 1)[1].strip() for ln in fh if ln.startswith("model name"))
    except (OSError, StopIteration):
        return platform.machine()


def constant_graph(obs_dim: int, action: np.ndarray) -> bytes:
    """An ONNX graph whose action is ``action`` whatever the observation (a Gemm with zero
    weights: finite observations give exactly the bias)."""
    import onnx
    from onnx import TensorProto, helper, numpy_helper

    w = numpy_helper.from_array(np.zeros((action.size, obs_dim), np.float32), "w")
    b = numpy_helper.from_array(action.astype(np.float32), "b")
    graph = helper.make_graph(
        [helper.make_node("Gemm", ["obs", "w", "b"], ["action"], transB=1)],
        "constant_residual",
        [helper.make_tensor_value_info("obs", TensorProto.FLOAT, ["batch", obs_dim])],
        [helper.make_tensor_value_info("action", TensorProto.FLOAT, ["batch", action.size])],
        initializer=[w, b],
    )
    m = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    m.ir_version = 8
    onnx.checker.check_model(m)
    return m.SerializeToString()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--protocol", default="v2", help="protocol whose tasks and keywords to use (default v2)")
    ap.add_argument("--seeds", type=seeds_arg, default=list(range(1_000_000, 1_000_008)))
    ap.add_argument("--residual", default="footholds")
    ap.add_argument("--magnitude", type=float, default=1e-4)
    ap.add_argument("--signs", default="plus,minus,alt", help=f"comma-separated, of {sorted(SIGNS)}")
    ap.add_argument("--tasks", default=None, help="comma-separated protocol task names (default: all)")
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--out", default=None, help="directory for entries, protocol, cards (default: temporary)")
    args = ap.parse_args()
    signs = args.signs.split(",")
    for s in signs:
        if s not in SIGNS:
            ap.error(f"--signs: {s!r} is not one of {sorted(SIGNS)}")
    if not 0.0 < args.magnitude <= 1.0:
        ap.error(f"--magnitude {args.magnitude}: expected a value in (0, 1]")

    from cheetah3_gym.app.cli import main as cli
    from cheetah3_gym.scores.policy import POLICY_FORMAT, expected_dims
    from cheetah3_gym.scores.protocol import load_protocol

    base = load_protocol(args.protocol)
    data = copy.deepcopy(base.data)
    data.pop("hash", None)
    data.update(name=f"{base.name}-noise", frozen=False, description="evaluation_noise.py: " + base.name)
    if args.tasks:
        wanted = args.tasks.split(",")
        known = [t["name"] for t in data["tasks"]]
        if not wanted or any(w not in known for w in wanted):
            ap.error(f"--tasks {args.tasks!r}: expected comma-separated names from {known}")
        data["tasks"] = [t for t in data["tasks"] if t["name"] in wanted]
    for task in data["tasks"]:
        task["seeds"], task["episodes"] = list(args.seeds), len(args.seeds)
    with contextlib.ExitStack() as stack:
        out = Path(args.out) if args.out else Path(stack.enter_context(tempfile.TemporaryDirectory()))
        out.mkdir(parents=True, exist_ok=True)
        proto = out / "protocol.json"
        proto.write_text(json.dumps(data, indent=1))
        obs_dim, action_dim = expected_dims(load_protocol(str(proto)), {"residual": args.residual})
        entries = {"reference": "reference"}
        for s in signs:
            graph = constant_graph(obs_dim, args.magnitude * SIGNS[s](action_dim))
            path = out / f"constant_{s}.onnx"
            path.write_bytes(graph)
            side = {
                "format": POLICY_FORMAT,
                "residual": args.residual,
                "residual_scale": 1.0,
                "env_kwargs": {},
                "obs_dim": obs_dim,
                "action_dim": action_dim,
                "observation_normalization": None,
                "author": "benchmarks/evaluation_noise.py",
                "description": f"constant {args.residual} residual {args.magnitude:g} ({s}), no learning",
                "trained_on": {},
                "onnx_sha256": hashlib.sha256(graph).hexdigest(),
            }
            path.with_suffix(".json").write_text(json.dumps(side, indent=1))
            entries[f"constant {s}"] = str(path)
        import mujoco
        import numba

        print(
            f"# {base.name}'s tasks on seeds {args.seeds[0]}..{args.seeds[-1]} ({len(args.seeds)} a task); "
            f"{cpu_model()}, mujoco {mujoco.__version__}, "
            f"numba {numba.__version__}, numpy {np.__version__}"
        )
        names = [t["name"] for t in data["tasks"]]
        print("| entry | " + " | ".join(names) + " | mean of task means |")
        print("|---" * (len(names) + 2) + "|")
        for label, entry in entries.items():
            card = out / f"card_{label.replace(' ', '_')}.json"
            with contextlib.redirect_stdout(io.StringIO()):
                rc = cli(
                    [
                        "score",
                        entry,
                        "--protocol",
                        str(proto),
                        "--workers",
                        str(args.workers),
                        "--out",
                        str(card),
                    ]
                )
            if rc != 0:
                raise SystemExit(f"scoring {label} failed (exit {rc})")
            c = json.loads(card.read_text())
            cells = []
            for t in names:
                eps = [e for e in c["episodes"] if e["task"] == t]
                wins, mean = sum(bool(e["success"]) for e in eps), np.mean([e["score"] for e in eps])
                cells.append(f"{wins}/{len(eps)}, {mean:.1f}")
            print(f"| {label} | " + " | ".join(cells) + f" | {c['overall']['mean']:.1f} |", flush=True)


if __name__ == "__main__":
    main()
