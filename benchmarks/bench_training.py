"""Training throughput: what a PPO training step costs, and how close training comes to
the bare environment's speed on the same cores, for each VecEnv backend (``training.vecenv``).

On the treadmill task with foothold residuals (the ``treadmill_ppo`` configuration's
algorithm, its ``batch_size`` and ``n_epochs``), it prints:

1. bare env steps/s with 1 and 2 worker processes (zero actions through ``SubprocVecEnv``);
2. the cost split of a training step, per env step: the env step in process, the policy's
   forward pass on the batch of all envs (as ``collect_rollouts`` makes it), ``VecNormalize``,
   the IPC overhead (one env in a ``SubprocVecEnv`` process against in a ``DummyVecEnv``),
   the Ray round trip (one actor against in process), and the PPO update per 2048 samples;
3. training steps/s of a short PPO run (``learn``, rollouts and updates) for subproc 2x1,
   subproc 1x2, ray 1 actor x 2 envs and ray 2 actors x 1 env, and its ratio to the bare
   env's steps/s with the same number of processes;
4. the projected steps/s of a cluster of N nodes of C cores, one actor of k envs per core,
   n = N C k envs in all:

       S(N) = n / (k t_env + t_ray + n (t_inf + t_norm + u))

   One vector step takes an actor's k env steps (``t_env`` each, the actors in parallel)
   and its round trip ``t_ray``, then the learner's inference and normalisation of the n
   results (``t_inf``, ``t_norm`` per env: batching only makes inference cheaper, so this
   is a bound); PPO's update stops collection for ``u`` seconds per sample. S tends to
   1 / (t_inf + t_norm + u) as N grows: the learner's own work.

Run: nice -n 19 python benchmarks/bench_training.py [--steps 200] [--rollout 512] [--json]
(the figures depend on the load: run it on an idle machine to compare with other runs).
"""

import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")

import argparse  # noqa: E402
import json  # noqa: E402
import platform  # noqa: E402
import time  # noqa: E402
from importlib.metadata import version  # noqa: E402

import numpy as np  # noqa: E402
from stable_baselines3.common.vec_env import VecEnv  # noqa: E402

TASK, ENV_KWARGS = "treadmill", {"residual": "footholds"}


def cpu_model() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or "unknown"


def factory():
    from cheetah3_gym.training.environment import EnvFactory

    return EnvFactory(TASK, ENV_KWARGS)


def vec_steps_per_s(venv, steps: int) -> float:
    """Env steps per second of ``steps`` zero-action vector steps (after a reset and a warm-up)."""
    venv.seed(0)
    venv.reset()
    zeros = np.zeros((venv.num_envs,) + venv.action_space.shape, dtype=np.float32)
    for _ in range(5):
        venv.step(zeros)
    t = time.perf_counter()
    for _ in range(steps):
        venv.step(zeros)
    return steps * venv.num_envs / (time.perf_counter() - t)


def bare_env(steps: int) -> dict:
    from stable_baselines3.common.vec_env import DummyVecEnv

    from cheetah3_gym.training.vecenv import make_vec_env

    out = {}
    venv = DummyVecEnv([factory()])
    out["in_process_1"] = vec_steps_per_s(venv, steps)
    venv.close()
    for n in (1, 2):
        venv = make_vec_env(factory(), n)
        out[f"subproc_{n}"] = vec_steps_per_s(venv, steps)
        venv.close()
    return out


def ray_round_trip(steps: int, in_process: float) -> float:
    """Seconds a Ray actor's step costs beyond the env step (one actor of one env)."""
    from cheetah3_gym.training.vecenv import make_vec_env

    venv = make_vec_env(factory(), 1, backend="ray")
    try:
        rate = vec_steps_per_s(venv, steps)
    finally:
        venv.close()
    return 1.0 / rate - 1.0 / in_process


class ReplayVecEnv(VecEnv):
    """Returns one recorded step at once, every step: ``VecNormalize`` over it costs only
    the normalisation."""

    def __init__(self, venv: VecEnv):
        super().__init__(venv.num_envs, venv.observation_space, venv.action_space)
        self.obs = venv.reset()
        zeros = np.zeros((venv.num_envs,) + venv.action_space.shape, dtype=np.float32)
        self.result = venv.step(zeros)

    def reset(self):
        return self.obs.copy()

    def step_async(self, actions):
        pass

    def step_wait(self):
        obs, rew, done, infos = self.result
        return obs.copy(), rew.copy(), done.copy(), [dict(i) for i in infos]

    def close(self):
        pass

    def get_attr(self, attr_name, indices=None):
        return [None] * len(list(self._get_indices(indices)))

    def set_attr(self, attr_name, value, indices=None):
        pass

    def env_method(self, method_name, *method_args, indices=None, **method_kwargs):
        return [None] * len(list(self._get_indices(indices)))

    def env_is_wrapped(self, wrapper_class, indices=None):
        return [False] * len(list(self._get_indices(indices)))


def cost_split(steps: int, n_envs: int, rollout: int, algo: dict, policy_kwargs: dict) -> dict:
    """Seconds per env step of each part of a training step (module docstring, 2)."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

    torch.set_num_threads(1)
    inner = DummyVecEnv([factory() for _ in range(n_envs)])
    env_rate = vec_steps_per_s(inner, steps)
    out = {"env_step": 1.0 / env_rate}

    norm = VecNormalize(ReplayVecEnv(inner), gamma=algo["gamma"])
    norm.reset()
    zeros = np.zeros((n_envs,) + inner.action_space.shape, dtype=np.float32)
    t = time.perf_counter()
    for _ in range(steps):
        norm.step(zeros)
    out["vecnormalize"] = (time.perf_counter() - t) / (steps * n_envs)

    model = PPO(
        "MlpPolicy",
        VecNormalize(inner, gamma=algo["gamma"]),
        device="cpu",
        seed=0,
        policy_kwargs=policy_kwargs,
        **dict(algo, n_steps=rollout // n_envs),
    )
    obs = torch.as_tensor(model.env.reset(), dtype=torch.float32)
    with torch.no_grad():
        for _ in range(5):
            model.policy(obs)
        t = time.perf_counter()
        for _ in range(steps):
            model.policy(obs)
    out["inference"] = (time.perf_counter() - t) / (steps * n_envs)

    # The update on a full buffer of 2048 samples (random data: its cost does not depend on it).
    model2 = PPO(
        "MlpPolicy",
        model.env,
        device="cpu",
        seed=0,
        policy_kwargs=policy_kwargs,
        **dict(algo, n_steps=2048 // n_envs, target_kl=None),
    )
    from stable_baselines3.common.logger import configure

    model2.set_logger(configure(None, []))
    buf = model2.rollout_buffer
    rng = np.random.default_rng(0)
    buf.observations[:] = rng.normal(size=buf.observations.shape)
    buf.actions[:] = rng.normal(scale=0.1, size=buf.actions.shape)
    buf.rewards[:] = rng.normal(size=buf.rewards.shape)
    buf.values[:] = rng.normal(size=buf.values.shape)
    buf.log_probs[:] = rng.normal(size=buf.log_probs.shape)
    buf.episode_starts[:] = 0.0
    buf.compute_returns_and_advantage(torch.zeros(n_envs), np.zeros(n_envs, dtype=bool))
    buf.full = True
    t = time.perf_counter()
    model2.train()
    out["update_per_2048"] = time.perf_counter() - t
    out["update_per_sample"] = out["update_per_2048"] / 2048
    model.env.close()
    return out


def training_rate(backend: str, n_envs: int, envs_per_worker: int, rollout: int, rollouts: int, cfg) -> float:
    """Env steps per second of ``learn`` (rollouts and updates) over ``rollouts`` rollouts."""
    import torch
    from stable_baselines3 import PPO
    from stable_baselines3.common.vec_env import VecNormalize

    from cheetah3_gym.training.trainer import _policy_kwargs
    from cheetah3_gym.training.vecenv import make_vec_env

    torch.set_num_threads(1)
    venv = VecNormalize(
        make_vec_env(factory(), n_envs, backend=backend, envs_per_worker=envs_per_worker),
        gamma=cfg["algo"]["gamma"],
    )
    try:
        model = PPO(
            "MlpPolicy",
            venv,
            device="cpu",
            seed=0,
            policy_kwargs=_policy_kwargs(cfg),
            **dict(cfg["algo"], n_steps=rollout // n_envs),
        )
        model.learn(rollout // n_envs * n_envs)  # warm-up (first resets, first update)
        t = time.perf_counter()
        model.learn(rollouts * rollout, reset_num_timesteps=False)
        return rollouts * rollout / (time.perf_counter() - t)
    finally:
        venv.close()


def project(split: dict, t_ray: float, cores: int, k: int) -> dict[int, float]:
    """S(N) of the module docstring (4) for N = 1, 2, 4, 8 nodes of ``cores`` cores."""
    out = {}
    for n_nodes in (1, 2, 4, 8):
        n = n_nodes * cores * k
        per_env = split["inference"] + split["vecnormalize"] + split["update_per_sample"]
        # A negative round trip is noise (a loaded machine): counted as none.
        out[n_nodes] = n / (k * split["env_step"] + max(t_ray, 0.0) + n * per_env)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=200, help="vector steps of each speed measurement")
    ap.add_argument("--rollout", type=int, default=512, help="samples per rollout of the short runs")
    ap.add_argument("--rollouts", type=int, default=2, help="timed rollouts of each short run")
    ap.add_argument("--json", action="store_true")
    args = ap.parse_args()

    import ray

    from cheetah3_gym.training.config import load_config
    from cheetah3_gym.training.trainer import _policy_kwargs

    cfg = load_config(TASK, "ppo", overrides=[{"env": ENV_KWARGS}])
    cores = os.cpu_count() or 1
    load0 = os.getloadavg()
    packages = ("cheetah3-gym", "numpy", "torch", "stable-baselines3", "gymnasium", "mujoco", "ray")
    versions = {p: version(p) for p in packages}
    report: dict = {
        "cpu": cpu_model(),
        "cores": cores,
        "python": platform.python_version(),
        "versions": versions,
        "task": f"{TASK} {ENV_KWARGS}",
        "algo": {k: cfg["algo"][k] for k in ("batch_size", "n_epochs")} | {"rollout": args.rollout},
    }
    bare = bare_env(args.steps)
    report["bare_env_steps_per_s"] = bare
    split = cost_split(args.steps, 2, args.rollout, cfg["algo"], _policy_kwargs(cfg))
    split["ipc"] = 1.0 / bare["subproc_1"] - 1.0 / bare["in_process_1"]
    t_ray = ray_round_trip(args.steps, bare["in_process_1"])
    split["ray_round_trip"] = t_ray
    report["cost_per_env_step_s"] = split
    runs = {}
    for name, backend, n, k in (
        ("subproc 2x1", "subproc", 2, 1),
        ("subproc 1x2", "subproc", 2, 2),
        ("ray 1 actor x2", "ray", 2, 2),
        ("ray 2 actors x1", "ray", 2, 1),
    ):
        rate = training_rate(backend, n, k, args.rollout, args.rollouts, cfg)
        procs = n // k
        runs[name] = {"steps_per_s": rate, "ratio_to_bare": rate / bare[f"subproc_{procs}"]}
    assert not ray.is_initialized()
    report["training"] = runs
    report["cluster_projection_k1"] = project(split, t_ray, cores, 1)
    report["cluster_projection_k4"] = project(split, t_ray, cores, 4)
    report["loadavg"] = {"start": load0, "end": os.getloadavg()}
    if args.json:
        print(json.dumps(report, indent=1))
        return
    print(f"CPU {report['cpu']} ({cores} cores), Python {report['python']}")
    print("versions: " + ", ".join(f"{k} {v}" for k, v in versions.items()))
    print(f"load average at start {load0[0]:.2f}, at end {report['loadavg']['end'][0]:.2f}")
    algo = cfg["algo"]
    print(f"task {report['task']}; PPO batch_size {algo['batch_size']}, n_epochs {algo['n_epochs']}")
    print("\nbare env steps/s (zero actions)")
    print(f"  in process (DummyVecEnv, 1 env)   {bare['in_process_1']:8.1f}")
    for n in (1, 2):
        print(f"  SubprocVecEnv, {n} process(es)     {bare[f'subproc_{n}']:8.1f}")
    print("\ncost per env step of a training step (ms)")
    for key, label in (
        ("env_step", "env step (2 envs in process)"),
        ("inference", "policy forward (batch of 2, per env)"),
        ("vecnormalize", "VecNormalize"),
        ("ipc", "IPC (subproc 1 env vs in process)"),
        ("ray_round_trip", "Ray round trip (1 actor vs in process)"),
        ("update_per_sample", "PPO update, per sample"),
    ):
        print(f"  {label:40s} {1e3 * split[key]:8.3f}")
    print(f"  PPO update per 2048 samples (s)          {split['update_per_2048']:8.3f}")
    print(f"\ntraining steps/s (learn: {args.rollouts} rollouts of {args.rollout} samples, after one)")
    for name, r in runs.items():
        ratio = r["ratio_to_bare"]
        print(f"  {name:18s} {r['steps_per_s']:8.1f}   ratio to the bare env, same processes {ratio:.2f}")
    print(f"\nprojected steps/s, N nodes of C = {cores} cores, one actor per core:")
    print("  S(N) = n / (k t_env + t_ray + n (t_inf + t_norm + u)), n = N C k envs")
    for k in (1, 4):
        proj = report[f"cluster_projection_k{k}"]
        print(f"  k = {k} env(s) per actor: " + ", ".join(f"N={n}: {s:.0f}" for n, s in proj.items()))
    limit = 1 / (split["inference"] + split["vecnormalize"] + split["update_per_sample"])
    print(f"  (limit 1 / (t_inf + t_norm + u) = {limit:.0f} steps/s: the learner's own work)")


if __name__ == "__main__":
    main()
