"""Running a protocol's episodes for an entry, in parallel processes or on Ray.

Every episode is an :class:`EpisodeJob`, plain data (the env id and keywords, the seed,
and for a learned entry the ONNX bytes and the sidecar's normalisation), so that any
worker can run it and the result depends on nothing but the job: the environment is
reset with the protocol's seed, and the policy (the reference controller alone, or the
ONNX residual) is deterministic. Under a protocol with ``observe_task`` each job also
carries its task's one-hot (index, count), and the worker wraps that task's environment
in ``envs.wrappers.TaskObservation``, whatever the backend. The same entry therefore gives bit-identical
per-episode metrics whatever the backend and the number of workers
(``tests/scores/test_evaluate.py`` holds it). Wall-clock figures (``realtime_factor``,
per-episode wall time) are kept apart from the metrics.

Backends:

* ``process`` (default): ``workers`` processes (``spawn``), each keeping one environment
  per task; ``workers=1`` runs in this process.
* ``ray``: one Ray task per episode (``ray`` extra). ``address`` joins a running
  cluster (its nodes need this package installed); without it a local Ray instance is
  started with ``workers`` CPUs and shut down afterwards.

A policy that outputs NaN or inf fails that episode (``failure`` says why; the metrics
up to that step are kept and ``metrics["policy_failure"]`` is set, which scores 0); an
exception inside an episode fails that episode the same way. Neither stops the
evaluation.

Budgets (the protocol's ``limits``, ``scores.protocol.Limits``): an ONNX policy runs in its
own process (``scores.sandbox``), and each call may use ``policy_call_s`` of that process's
CPU time, and wait at most ``scores.sandbox.WALL_FACTOR`` times that in wall time (so that a
loaded host, which makes a 0.1 ms call wait a quarter of a second for a core, fails no
episode); each episode has ``episode_wall_s`` of wall time from its reset. A call or an
episode over its budget fails that episode with that reason (the policy's process is
killed and a fresh one serves the next episode), and the evaluation goes on. Before the
first episode, every task's keywords are checked against its environment and each
task's environment is built once (``check_tasks``), so that a protocol the environments
refuse stops at once with one line. Ctrl-C stops the evaluation: worker processes and
policy processes are ended, and ``KeyboardInterrupt`` reaches the caller, who has seen
every finished episode through ``progress`` (``cheetah3 score`` keeps them in a journal).
"""

from __future__ import annotations

import atexit
import dataclasses
import json
import math
import os
import signal
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from typing import Any

import numpy as np

from cheetah3_gym.files import jsonable
from cheetah3_gym.scores.protocol import canonical_json

TIMING_METRICS = ("realtime_factor",)
"""Metrics that measure the machine, not the episode: kept out of the compared metrics."""
BACKENDS = ("process", "ray")


@dataclass(frozen=True)
class EpisodeJob:
    task: str
    index: int
    seed: int
    env_id: str
    env_kwargs_json: str
    """The environment's keywords as canonical JSON (tuples as lists)."""
    policy_bytes: bytes | None = None
    policy_sha256: str | None = None
    normalization: dict | None = None
    run: int = 0
    """The recipe's run (training seed) this episode scores; 0 for a single entry."""
    limits: Any = None
    """The protocol's ``Limits`` (``evaluate`` sets them; None: the defaults)."""
    task_observation: tuple[int, int] | None = None
    """(index, count) of the task's one-hot appended to the observation under a protocol
    with ``observe_task`` (``envs.wrappers.TaskObservation``); None: the env's own."""


def make_jobs(protocol, entry, seeds: dict[str, tuple[int, ...]] | None = None) -> list[EpisodeJob]:
    """Every episode of ``protocol`` for ``entry``, round-robin over tasks (so that
    progress and ETA mix long and short tasks); for a recipe entry, every episode once per
    run (policy). ``seeds`` replaces the protocol's public seeds per task (a private split,
    ``scores.private``): same tasks, keywords and episode counts."""
    subs = [r.submission for r in entry.runs] if entry.kind == "recipe" else [entry.submission]
    if seeds is not None:
        for t in protocol.tasks:
            got = len(seeds.get(t.name, ()))
            if got != t.episodes:
                raise ValueError(f"seeds for task {t.name!r}: {got}: expected {t.episodes} (the protocol's)")
    jobs = []
    most = max(t.episodes for t in protocol.tasks)
    count = len(protocol.tasks)
    one_hot = {t.name: (k, count) if protocol.observe_task else None for k, t in enumerate(protocol.tasks)}
    for r, sub in enumerate(subs):
        policy_bytes = sub.onnx_bytes if sub is not None else None  # the bytes validated and hashed
        norm = sub.sidecar.normalization if sub is not None else None
        for i in range(most):
            for t in protocol.tasks:
                if i >= t.episodes:
                    continue
                kw = t.env_kwargs(entry.env_kwargs, protocol.policy_rate)
                jobs.append(
                    EpisodeJob(
                        t.name,
                        i,
                        (seeds[t.name] if seeds is not None else t.seeds)[i],
                        t.env_id,
                        canonical_json(kw),
                        policy_bytes,
                        sub.sha256 if sub is not None else None,
                        norm,
                        r,
                        task_observation=one_hot[t.name],
                    )
                )
    return jobs


# Per-process caches: one environment per (env id, keywords), one session per policy.
_ENVS: dict[tuple, Any] = {}
_POLICIES: dict[str, Any] = {}


def _env_key(job: EpisodeJob) -> tuple:
    return (job.env_id, job.env_kwargs_json, job.task_observation)


def _env_for(job: EpisodeJob):
    key = _env_key(job)
    env = _ENVS.get(key)
    if env is None:
        import gymnasium as gym
        from gymnasium.envs.registration import load_env_creator

        import cheetah3_gym.registration  # noqa: F401  (registers the ids)
        from cheetah3_gym.envs.wrappers import EpisodeMetricsInfo

        kwargs = {
            k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(job.env_kwargs_json).items()
        }
        base = load_env_creator(gym.spec(job.env_id).entry_point)(**kwargs)
        steps = int(math.ceil(base.episode_duration_s * base.policy_rate - 1e-9))
        env = EpisodeMetricsInfo(gym.wrappers.TimeLimit(base, steps))
        if job.task_observation is not None:
            from cheetah3_gym.envs.wrappers import TaskObservation

            env = TaskObservation(env, *job.task_observation)
        _ENVS[key] = env
    return env


def _policy_for(job: EpisodeJob, env, limits):
    """The job's policy process (one per policy and worker; a fresh one after a kill)."""
    if job.policy_bytes is None:
        return None
    pol = _POLICIES.get(job.policy_sha256)
    if pol is None or not pol.alive():
        from cheetah3_gym.scores.policy import OnnxPolicy

        pol = OnnxPolicy(
            job.policy_bytes,
            job.normalization,
            name=f"policy {job.policy_sha256[:12]}",
            obs_dim=int(env.observation_space.shape[0]),
            action_dim=int(env.action_space.shape[0]),
            memory_mib=limits.policy_memory_mib,
            call_s=limits.policy_call_s,
        )
        _POLICIES[job.policy_sha256] = pol
    return pol


@atexit.register
def _close_policies() -> None:
    while _POLICIES:
        _POLICIES.popitem()[1].close()


def run_episode(job: EpisodeJob) -> dict[str, Any]:
    """Run one episode; returns ``task``, ``index``, ``seed``, ``metrics`` (JSON-ready,
    timing left out), ``score``, ``success``, ``failure`` (None or the reason) and
    ``timing`` (``wall_s``, ``realtime_factor``)."""
    from cheetah3_gym.scores.protocol import Limits
    from cheetah3_gym.scores.safety import clean_text
    from cheetah3_gym.scores.sandbox import WALL_FACTOR, PolicyError, PolicyTimeout
    from cheetah3_gym.scores.scoring import episode_score

    limits = job.limits or Limits()
    t0 = time.perf_counter()
    failure = None
    metrics: dict[str, Any] = {}
    env = None
    try:
        env = _env_for(job)
        policy = _policy_for(job, env, limits)
        if policy is not None:
            policy.set_bounds(env.action_space.low, env.action_space.high)
        deadline = time.monotonic() + limits.episode_wall_s
        obs, info = env.reset(seed=job.seed)
        step = 0
        while True:
            if policy is None:
                action = None
            else:
                wall = min(WALL_FACTOR * limits.policy_call_s, deadline - time.monotonic())
                try:
                    action = policy(obs, timeout=limits.policy_call_s, wall_s=max(wall, 0.0))
                except PolicyTimeout as e:
                    if e.reason == "cpu":
                        failure = (
                            f"policy call over its budget of {limits.policy_call_s:g} s of CPU time "
                            f"(limits.policy_call_s) at step {step}: the episode fails"
                        )
                    elif wall < WALL_FACTOR * limits.policy_call_s:
                        failure = _over_wall(limits, step)
                    else:
                        failure = (
                            f"policy call waited over {WALL_FACTOR * limits.policy_call_s:g} s of wall time "
                            f"({WALL_FACTOR:g} x limits.policy_call_s) at step {step}: the episode fails"
                        )
                    metrics = env.unwrapped.episode_metrics()
                    break
                except PolicyError as e:
                    failure = f"policy failed at step {step}: {e}: the episode fails"
                    metrics = env.unwrapped.episode_metrics()
                    break
                if not np.isfinite(action).all():
                    bad = int((~np.isfinite(action)).sum())
                    failure = f"policy output {bad} non-finite value(s) at step {step}: the episode fails"
                    metrics = env.unwrapped.episode_metrics()
                    break
            obs, _, terminated, truncated, info = env.step(action)
            step += 1
            if terminated or truncated:
                metrics = info.get("metrics") or env.unwrapped.episode_metrics()
                break
            if time.monotonic() > deadline:
                failure = _over_wall(limits, step)
                metrics = env.unwrapped.episode_metrics()
                break
    except Exception as e:  # an episode's failure never stops the evaluation
        failure = clean_text(f"{type(e).__name__}: {e}")
        try:
            metrics = env.unwrapped.episode_metrics() if env is not None else {}
        except Exception:
            metrics = {}
        _ENVS.pop(_env_key(job), None)
    metrics = jsonable(dict(metrics))
    timing = {"wall_s": time.perf_counter() - t0}
    for k in TIMING_METRICS:
        if k in metrics:
            timing[k] = metrics.pop(k)
    if failure is not None:
        metrics["policy_failure"] = failure
        metrics["success"] = False
    score = episode_score(job.task, metrics)
    return {
        "task": job.task,
        "index": job.index,
        "run": job.run,
        "seed": job.seed,
        "score": score,
        "success": bool(metrics.get("success")),
        "failure": failure,
        "metrics": metrics,
        "timing": timing,
    }


def _over_wall(limits, step: int) -> str:
    return (
        f"episode over its wall budget of {limits.episode_wall_s:g} s (limits.episode_wall_s) "
        f"at step {step}: the episode fails"
    )


def _worker_init() -> None:
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # Ctrl-C is the parent's: it ends the workers


def check_tasks(protocol, entry, jobs: list[EpisodeJob]) -> None:
    """Refuse (``ProtocolError``, one line) a protocol whose tasks the environments do not
    accept, before any episode runs: keywords against each environment's, then each
    task's environment built once (kept for the episodes of this process)."""
    from cheetah3_gym.scores.protocol import ProtocolError, check_task_keywords

    check_task_keywords(protocol, entry.env_kwargs)
    seen = set()
    for job in jobs:
        key = _env_key(job)
        if key in seen:
            continue
        seen.add(key)
        try:
            _env_for(job)
        except Exception as e:
            raise ProtocolError(
                f"protocol {protocol.name!r}, task {job.task!r}: {job.env_id} refuses its keywords "
                f"({type(e).__name__}: {e})"
            ) from None


def _run_process(jobs: list[EpisodeJob], workers: int) -> Iterator[dict]:
    if workers == 1:
        for job in jobs:
            yield run_episode(job)
        return
    import multiprocessing as mp
    from concurrent.futures import ProcessPoolExecutor, as_completed

    from cheetah3_gym.processes import worker_environment

    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(max_workers=workers, mp_context=ctx, initializer=_worker_init) as pool:
        with worker_environment():  # one BLAS thread per worker; the workers start at submit
            futures = [pool.submit(run_episode, job) for job in jobs]
        try:
            for fut in as_completed(futures):
                yield fut.result()
        except BaseException:
            for fut in futures:
                fut.cancel()
            # End the workers now (their policy processes die with them) instead of
            # waiting for their episodes to finish.
            for proc in list((getattr(pool, "_processes", None) or {}).values()):
                proc.kill()
            raise


def _run_ray(jobs: list[EpisodeJob], workers: int, address: str | None) -> Iterator[dict]:
    try:
        import ray
    except ImportError:
        raise RuntimeError("--backend ray needs Ray: pip install 'cheetah3-gym[ray]'") from None
    started = False
    if not ray.is_initialized():
        import cheetah3_gym
        from cheetah3_gym.processes import WORKER_ENVIRONMENT

        # The folder that holds the cheetah3_gym package (not the package itself, whose
        # sub-packages would then import under generic top-level names).
        root = os.path.dirname(os.path.dirname(os.path.abspath(cheetah3_gym.__file__)))
        env_vars = dict(WORKER_ENVIRONMENT)
        if address is None:
            env_vars["PYTHONPATH"] = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
            ray.init(
                num_cpus=workers,
                include_dashboard=False,
                log_to_driver=False,
                runtime_env={"env_vars": env_vars},
            )
        else:
            ray.init(address=address, runtime_env={"env_vars": env_vars}, log_to_driver=False)
        started = True
    try:
        remote = ray.remote(num_cpus=1, max_retries=0)(run_episode)
        pending = [remote.remote(job) for job in jobs]
        while pending:
            done, pending = ray.wait(pending, num_returns=1)
            for ref in done:
                yield ray.get(ref)
    finally:
        if started:
            ray.shutdown()


def evaluate(
    protocol,
    entry,
    *,
    seeds: dict[str, tuple[int, ...]] | None = None,
    workers: int = 1,
    backend: str = "process",
    address: str | None = None,
    progress: Callable[[dict, int, int], None] | None = None,
) -> tuple[list[dict], dict]:
    """Run every episode of ``protocol`` for ``entry``; returns (episodes in protocol
    order, run info: backend, workers, wall_s)."""
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}: expected one of {list(BACKENDS)}")
    if isinstance(workers, bool) or not isinstance(workers, int) or workers < 1:
        raise ValueError(f"workers = {workers!r}: expected an int >= 1")
    if address is not None and backend != "ray":
        raise ValueError(f"address = {address!r}: only the ray backend joins a cluster (--backend ray)")
    limits = protocol.limits
    jobs = [dataclasses.replace(j, limits=limits) for j in make_jobs(protocol, entry, seeds)]
    check_tasks(protocol, entry, jobs)
    t0 = time.perf_counter()
    it = _run_process(jobs, workers) if backend == "process" else _run_ray(jobs, workers, address)
    results = []
    for r in it:
        results.append(r)
        if progress is not None:
            progress(r, len(results), len(jobs))
    order = {name: k for k, name in enumerate(protocol.task_names)}
    results.sort(key=lambda r: (r.get("run", 0), order[r["task"]], r["index"]))
    return results, {"backend": backend, "workers": workers, "wall_s": time.perf_counter() - t0}
