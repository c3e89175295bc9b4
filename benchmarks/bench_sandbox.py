"""Cost of running an ONNX policy in its own process (``scores.sandbox``) against an
in-process onnxruntime session: wall and CPU per call, and one smoke treadmill episode
driven both ways (the actions must be identical).

    python benchmarks/bench_sandbox.py [--policy scores/entries/treadmill_ppo_footholds.onnx]
                                       [--calls 2000]
"""

from __future__ import annotations

import argparse
import os
import resource
import time

import numpy as np


def _session(data: bytes):
    import onnxruntime as ort

    opts = ort.SessionOptions()
    opts.intra_op_num_threads = 1
    opts.inter_op_num_threads = 1
    opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
    return ort.InferenceSession(data, sess_options=opts, providers=["CPUExecutionProvider"])


def _cpu_self() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def _cpu_of(pid: int) -> float:
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def calls(data: bytes, n: int) -> None:
    from cheetah3_gym.scores.sandbox import PolicyProcess

    proc = PolicyProcess(data, obs_dim=107, action_dim=12, memory_mib=1024)
    sess = _session(data)
    xs = np.random.default_rng(0).normal(size=(n, 1, 107)).astype(np.float32)
    for x in xs[:50]:
        proc.run(x, 1.0), sess.run(["action"], {"obs": x})
    c0, m0, t0 = _cpu_of(proc.proc.pid), _cpu_self(), time.perf_counter()
    a = [proc.run(x, 0.25) for x in xs]
    c1, m1, t1 = _cpu_of(proc.proc.pid), _cpu_self(), time.perf_counter()
    b = [sess.run(["action"], {"obs": x})[0] for x in xs]
    m2, t2 = _cpu_self(), time.perf_counter()
    proc.close()
    print(
        f"per call: sandbox {(t1 - t0) / n * 1e6:.0f} µs wall, {(m1 - m0) / n * 1e6:.0f} + "
        f"{(c1 - c0) / n * 1e6:.0f} µs CPU (scorer + policy process); in process "
        f"{(t2 - t1) / n * 1e6:.0f} µs wall, {(m2 - m1) / n * 1e6:.0f} µs CPU; identical: "
        f"{all(np.array_equal(u, v) for u, v in zip(a, b, strict=True))}"
    )


def episode(path: str) -> None:
    from cheetah3_gym.scores.entries import load_entry
    from cheetah3_gym.scores.evaluate import _env_for, make_jobs
    from cheetah3_gym.scores.protocol import load_protocol

    protocol = load_protocol("smoke")
    entry = load_entry(path, protocol)
    job = next(j for j in make_jobs(protocol, entry) if j.task == "treadmill")
    env = _env_for(job)
    sub = entry.submission
    pol = sub.make_policy()
    pol.set_bounds(env.action_space.low, env.action_space.high)
    sess = _session(sub.onnx_bytes)
    norm = sub.sidecar.normalization

    def in_process(obs):
        x = np.asarray(obs, dtype=np.float64)
        if norm is not None:
            std = np.sqrt(np.asarray(norm["var"]) + norm["epsilon"])
            x = np.clip((x - np.asarray(norm["mean"])) / std, -norm["clip_obs"], norm["clip_obs"])
        a = sess.run(["action"], {"obs": x.astype(np.float32).reshape(1, -1)})[0].reshape(-1)
        return np.clip(a.astype(np.float64), env.action_space.low, env.action_space.high)

    actions = {}
    for name, f in (("sandbox", lambda o: pol(o, timeout=0.25)), ("in process", in_process)):
        obs, _ = env.reset(seed=job.seed)
        acts, t_pol, t0 = [], 0.0, time.perf_counter()
        while True:
            t = time.perf_counter()
            acts.append(f(obs))
            t_pol += time.perf_counter() - t
            obs, _, terminated, truncated, _ = env.step(acts[-1])
            if terminated or truncated:
                break
        actions[name] = acts
        print(
            f"episode, {name}: {time.perf_counter() - t0:.2f} s, {len(acts)} calls, "
            f"{t_pol / len(acts) * 1e6:.0f} µs per call"
        )
    same = all(np.array_equal(u, v) for u, v in zip(actions["sandbox"], actions["in process"], strict=True))
    print(f"identical actions: {same}")
    pol.close()


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--policy", default="scores/entries/treadmill_ppo_footholds.onnx")
    ap.add_argument("--calls", type=int, default=2000)
    args = ap.parse_args()
    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    print(f"load average: {os.getloadavg()[0]:.1f} on {os.cpu_count()} CPUs")
    with open(args.policy, "rb") as f:
        calls(f.read(), args.calls)
    episode(args.policy)


if __name__ == "__main__":
    main()
