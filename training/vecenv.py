"""Vectorised training environments: several envs per worker process, or per Ray actor.

``make_vec_env(factory, n_envs, backend=..., envs_per_worker=...)`` builds the training
``VecEnv``:

=============  ===============  ===================================================================
backend        envs_per_worker  VecEnv
=============  ===============  ===================================================================
``subproc``    1                stable-baselines3's own ``SubprocVecEnv`` (one process per env)
``subproc``    k > 1            ``MultiEnvSubprocVecEnv``: ``n_envs / k`` processes of k envs each
``ray``        k >= 1           ``RayVecEnv``: ``n_envs / k`` Ray actors of k envs each, on the nodes
                                of the cluster at ``address`` or on a local Ray instance
``inprocess``  (any)            ``InProcessVecEnv``: every env in the learner's own process, no
                                worker to start (tiny runs, tests, one-env debugging)
=============  ===============  ===================================================================

Every backend has ``SubprocVecEnv``'s semantics, env for env: a step that ends an episode
resets that env and puts the last observation in ``info["terminal_observation"]``;
``reset()`` passes each env its own entry of ``_seeds`` and ``_options`` (the trainer's
exact resume sets ``_seeds`` one per env) and keeps ``reset_infos``; ``env_method``,
``get_attr``, ``set_attr`` and ``env_is_wrapped`` take ``indices``. The envs of a worker
are stepped one after the other in the order of their indices, and each env is built by the
same factory and reset with the same seed whatever backend holds it, so the same seed gives
the same observations, rewards and episodes bit for bit on every backend.

A worker receives one message per vector step (the actions of its envs) and answers with
one (their results), so ``envs_per_worker`` envs share the cost of a pipe or Ray round trip.
The policy is evaluated by the learner once per vector step on the stacked observations of
all envs (stable-baselines3's ``collect_rollouts``): inference is already batched across
workers. Ray is imported only by ``RayVecEnv`` (the ``ray`` extra).
"""

from __future__ import annotations

import multiprocessing as mp
import os
import traceback
from collections.abc import Callable, Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecEnv
from stable_baselines3.common.vec_env.base_vec_env import CloudpickleWrapper, VecEnvIndices, VecEnvStepReturn
from stable_baselines3.common.vec_env.patch_gym import _patch_env
from stable_baselines3.common.vec_env.subproc_vec_env import _stack_obs

from cheetah3_gym.processes import WORKER_ENVIRONMENT, worker_environment
from cheetah3_gym.training.config import BACKENDS


class EnvGroup:
    """The envs of one worker, stepped in sequence; each method answers for all of them
    (``step``, ``reset``) or for the local ``indices`` given, in their order. It runs inside
    a worker process (``MultiEnvSubprocVecEnv``) or a Ray actor (``RayVecEnv``)."""

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]]):
        self.envs = [_patch_env(fn()) for fn in env_fns]
        self.reset_infos: list[dict] = [{} for _ in self.envs]

    def spaces(self) -> tuple[gym.Space, gym.Space]:
        return self.envs[0].observation_space, self.envs[0].action_space

    def step(self, actions: np.ndarray) -> list[tuple]:
        """``(obs, reward, done, info, reset_info)`` of each env, as ``SubprocVecEnv``'s
        worker gives them (auto-reset on done; ``reset_info`` is that of the env's last reset)."""
        out = []
        for i, (env, action) in enumerate(zip(self.envs, actions, strict=True)):
            obs, reward, terminated, truncated, info = env.step(action)
            done = terminated or truncated
            info["TimeLimit.truncated"] = truncated and not terminated
            if done:
                info["terminal_observation"] = obs
                obs, self.reset_infos[i] = env.reset()
            out.append((obs, reward, done, info, self.reset_infos[i]))
        return out

    def reset(self, seeds_options: Sequence[tuple[int | None, dict]]) -> list[tuple]:
        """``(obs, reset_info)`` of each env reset with its ``(seed, options)``."""
        out = []
        for i, (env, (seed, options)) in enumerate(zip(self.envs, seeds_options, strict=True)):
            maybe_options = {"options": options} if options else {}
            obs, self.reset_infos[i] = env.reset(seed=seed, **maybe_options)
            out.append((obs, self.reset_infos[i]))
        return out

    def env_method(self, indices: Sequence[int], name: str, args: tuple, kwargs: dict) -> list:
        return [self.envs[i].get_wrapper_attr(name)(*args, **kwargs) for i in indices]

    def get_attr(self, indices: Sequence[int], name: str) -> list:
        return [self.envs[i].get_wrapper_attr(name) for i in indices]

    def set_attr(self, indices: Sequence[int], name: str, value: Any) -> list:
        for i in indices:
            setattr(self.envs[i], name, value)
        return [None for _ in indices]

    def has_attr(self, indices: Sequence[int], name: str) -> list[bool]:
        out = []
        for i in indices:
            try:
                self.envs[i].get_wrapper_attr(name)
                out.append(True)
            except AttributeError:
                out.append(False)
        return out

    def is_wrapped(self, indices: Sequence[int], wrapper_class: type[gym.Wrapper]) -> list[bool]:
        from stable_baselines3.common.env_util import is_wrapped

        return [is_wrapped(self.envs[i], wrapper_class) for i in indices]

    def render(self, indices: Sequence[int]) -> list:
        return [self.envs[i].render() for i in indices]

    def close(self) -> None:
        for env in self.envs:
            env.close()


class _GroupedVecEnv(VecEnv):
    """A VecEnv of ``n_workers`` ``EnvGroup``s of ``envs_per_worker`` envs each: env ``i``
    is env ``i % k`` of worker ``i // k``. Subclasses say how a request reaches a worker
    (``_send``: a handle) and how its answers come back (``_gather``: in handle order)."""

    def __init__(self, n_workers: int, envs_per_worker: int):
        self.n_workers = n_workers
        self.envs_per_worker = envs_per_worker
        self.waiting = False
        self.closed = False
        self._pending: list = []
        observation_space, action_space = self._gather([self._send(0, "spaces")])[0]
        super().__init__(n_workers * envs_per_worker, observation_space, action_space)

    def _send(self, worker: int, method: str, *args):
        raise NotImplementedError

    def _gather(self, handles: list) -> list:
        raise NotImplementedError

    def _per_worker(self, indices: VecEnvIndices, method: str, *args) -> list:
        """``EnvGroup.method(local_indices, *args)`` on the workers that hold ``indices``,
        one request each, sent together; the answers in the order of ``indices``."""
        k = self.envs_per_worker
        order = [int(i) for i in self._get_indices(indices)]
        local: dict[int, list[int]] = {}
        for i in order:
            if not 0 <= i < self.num_envs:
                raise IndexError(f"env index {i} out of range: this VecEnv has {self.num_envs} envs")
            local.setdefault(i // k, []).append(i % k)
        workers = list(local)
        answers = self._gather([self._send(w, method, local[w], *args) for w in workers])
        by_env = {}
        for w, answer in zip(workers, answers, strict=True):
            for j, a in zip(local[w], answer, strict=True):
                by_env[w * k + j] = a
        return [by_env[i] for i in order]

    def step_async(self, actions: np.ndarray) -> None:
        k = self.envs_per_worker
        self._pending = [self._send(w, "step", actions[w * k : (w + 1) * k]) for w in range(self.n_workers)]
        self.waiting = True

    def step_wait(self) -> VecEnvStepReturn:
        results = [r for group in self._gather(self._pending) for r in group]
        self._pending = []
        self.waiting = False
        obs, rews, dones, infos, reset_infos = zip(*results, strict=True)
        self.reset_infos = list(reset_infos)
        return _stack_obs(obs, self.observation_space), np.stack(rews), np.stack(dones), list(infos)

    def reset(self):
        k = self.envs_per_worker
        pairs = list(zip(self._seeds, self._options, strict=True))
        handles = [self._send(w, "reset", pairs[w * k : (w + 1) * k]) for w in range(self.n_workers)]
        results = [r for group in self._gather(handles) for r in group]
        obs, reset_infos = zip(*results, strict=True)
        self.reset_infos = list(reset_infos)
        # Seeds and options are used once (as SubprocVecEnv does).
        self._reset_seeds()
        self._reset_options()
        return _stack_obs(obs, self.observation_space)

    def get_images(self) -> Sequence[np.ndarray | None]:
        if self.render_mode != "rgb_array":
            return [None] * self.num_envs
        return self._per_worker(None, "render")

    def has_attr(self, attr_name: str) -> bool:
        return all(self._per_worker(None, "has_attr", attr_name))

    def get_attr(self, attr_name: str, indices: VecEnvIndices = None) -> list[Any]:
        return self._per_worker(indices, "get_attr", attr_name)

    def set_attr(self, attr_name: str, value: Any, indices: VecEnvIndices = None) -> None:
        self._per_worker(indices, "set_attr", attr_name, value)

    def env_method(
        self, method_name: str, *method_args, indices: VecEnvIndices = None, **method_kwargs
    ) -> list[Any]:
        return self._per_worker(indices, "env_method", method_name, method_args, method_kwargs)

    def env_is_wrapped(self, wrapper_class: type[gym.Wrapper], indices: VecEnvIndices = None) -> list[bool]:
        return self._per_worker(indices, "is_wrapped", wrapper_class)


# -- worker processes ------------------------------------------------------------------------
def _worker(remote, parent_remote, env_fns_wrapper: CloudpickleWrapper) -> None:
    """Serve one ``EnvGroup`` over a pipe: ``(method, args)`` in, ``(ok, answer)`` out; an
    exception goes back as ``(False, (exception, traceback text))`` and the worker serves on."""
    parent_remote.close()
    try:
        group = EnvGroup(env_fns_wrapper.var)
    except BaseException as exc:  # noqa: BLE001  (sent to the parent, which raises it)
        remote.send((False, _picklable(exc)))
        remote.close()
        return
    while True:
        try:
            method, args = remote.recv()
        except (EOFError, KeyboardInterrupt):
            break
        if method == "close":
            group.close()
            remote.send((True, None))
            remote.close()
            break
        try:
            remote.send((True, getattr(group, method)(*args)))
        except KeyboardInterrupt:
            break
        except BaseException as exc:  # noqa: BLE001
            remote.send((False, _picklable(exc)))


def _picklable(exc: BaseException) -> tuple[BaseException, str]:
    import pickle

    text = "".join(traceback.format_exception(exc))
    try:
        pickle.loads(pickle.dumps(exc))
    except Exception:  # noqa: BLE001  (not picklable: send its text)
        exc = RuntimeError(f"{type(exc).__name__}: {exc}")
    return exc, text


class MultiEnvSubprocVecEnv(_GroupedVecEnv):
    """``n_workers`` processes, each stepping ``envs_per_worker`` envs in sequence (one pipe
    message per worker per step); ``env_fns`` in env order. Workers start with
    ``cheetah3_gym.processes.worker_environment()`` (one BLAS thread each) and, as with
    ``SubprocVecEnv``, the ``forkserver`` start method where there is one."""

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env]],
        envs_per_worker: int,
        start_method: str | None = None,
    ):
        n_workers = _n_workers(len(env_fns), envs_per_worker)
        if start_method is None:
            start_method = "forkserver" if "forkserver" in mp.get_all_start_methods() else "spawn"
        ctx = mp.get_context(start_method)
        self.remotes, work_remotes = zip(*[ctx.Pipe() for _ in range(n_workers)], strict=True)
        self.processes = []
        k = envs_per_worker
        with worker_environment():  # one BLAS thread per worker (the workers start here)
            for w, (work_remote, remote) in enumerate(zip(work_remotes, self.remotes, strict=True)):
                fns = CloudpickleWrapper(list(env_fns[w * k : (w + 1) * k]))
                process = ctx.Process(target=_worker, args=(work_remote, remote, fns), daemon=True)
                process.start()
                self.processes.append(process)
                work_remote.close()
        try:
            super().__init__(n_workers, envs_per_worker)
        except BaseException:
            for process in self.processes:
                process.kill()
            raise

    def _send(self, worker: int, method: str, *args) -> int:
        self.remotes[worker].send((method, args))
        return worker

    def _gather(self, handles: list[int]) -> list:
        answers = [self.remotes[w].recv() for w in handles]
        for w, (ok, answer) in zip(handles, answers, strict=True):
            if not ok:
                exc, text = answer
                exc.add_note(f"(raised in env worker process {w}):\n{text}")
                raise exc
        return [answer for _, answer in answers]

    def close(self) -> None:
        if self.closed:
            return
        if self.waiting:
            self._gather(self._pending)
        for remote in self.remotes:
            remote.send(("close", ()))
        for remote in self.remotes:
            try:
                remote.recv()
            except EOFError:
                pass
        for process in self.processes:
            process.join()
        for remote in self.remotes:
            remote.close()
        self.closed = True


# -- Ray actors ------------------------------------------------------------------------------
class RayVecEnv(_GroupedVecEnv):
    """``n_workers`` Ray actors (``num_cpus`` each, spread over the cluster's nodes), each
    holding ``envs_per_worker`` envs; a step is issued to every actor, then gathered in env
    order (``ray.get`` of the list). Connects to the cluster at ``address`` (``ray.init(
    address=...)``) or, when none is given, starts a local instance with one CPU per actor,
    unless Ray is initialised already (then the caller's instance is used and left running).
    The actors' environment gets ``WORKER_ENVIRONMENT`` (one BLAS thread each)."""

    def __init__(
        self,
        env_fns: Sequence[Callable[[], gym.Env]],
        envs_per_worker: int,
        *,
        address: str | None = None,
        num_cpus: float = 1,
    ):
        try:
            import ray
        except ImportError:
            raise RuntimeError("backend = 'ray' needs Ray: pip install 'cheetah3-gym[ray]'") from None
        n_workers = _n_workers(len(env_fns), envs_per_worker)
        self._ray = ray
        self._started_ray = False
        if not ray.is_initialized():
            env_vars = dict(WORKER_ENVIRONMENT)
            if address:
                ray.init(address=address, runtime_env={"env_vars": env_vars}, log_to_driver=False)
            else:
                import cheetah3_gym

                # The folder that holds the cheetah3_gym package (as scores.evaluate's pool).
                root = os.path.dirname(os.path.dirname(os.path.abspath(cheetah3_gym.__file__)))
                env_vars["PYTHONPATH"] = os.pathsep.join(p for p in (root, os.environ.get("PYTHONPATH")) if p)
                ray.init(
                    num_cpus=max(1, int(np.ceil(n_workers * num_cpus))),
                    include_dashboard=False,
                    log_to_driver=False,
                    runtime_env={"env_vars": env_vars},
                )
            self._started_ray = True
        try:
            actor = ray.remote(EnvGroup).options(num_cpus=num_cpus, scheduling_strategy="SPREAD")
            k = envs_per_worker
            self.actors = [actor.remote(list(env_fns[w * k : (w + 1) * k])) for w in range(n_workers)]
            super().__init__(n_workers, envs_per_worker)
        except BaseException:
            self._shutdown()
            raise

    def _send(self, worker: int, method: str, *args):
        return getattr(self.actors[worker], method).remote(*args)

    def _gather(self, handles: list) -> list:
        return self._ray.get(handles)

    def _shutdown(self) -> None:
        for actor in getattr(self, "actors", []):
            self._ray.kill(actor)
        self.actors = []
        if self._started_ray:
            self._ray.shutdown()
            self._started_ray = False

    def close(self) -> None:
        if self.closed:
            return
        try:
            if self.waiting:
                self._gather(self._pending)
            self._gather([a.close.remote() for a in self.actors])
        finally:
            self._shutdown()
            self.closed = True


# -- the factory -----------------------------------------------------------------------------
def _n_workers(n_envs: int, envs_per_worker: int) -> int:
    if isinstance(envs_per_worker, bool) or not isinstance(envs_per_worker, int) or envs_per_worker < 1:
        raise ValueError(f"envs_per_worker = {envs_per_worker!r}: expected an int >= 1")
    if n_envs < 1 or n_envs % envs_per_worker:
        raise ValueError(
            f"n_envs = {n_envs!r}: expected a positive multiple of envs_per_worker = {envs_per_worker}"
        )
    return n_envs // envs_per_worker


class InProcessVecEnv(DummyVecEnv):
    """SB3's ``DummyVecEnv`` (every env stepped in this process) with float64 rewards, as
    ``SubprocVecEnv`` returns them: ``DummyVecEnv`` keeps rewards in a float32 buffer, and
    that rounding would reach ``VecNormalize``'s return statistics and so the weights."""

    def __init__(self, env_fns: Sequence[Callable[[], gym.Env]]):
        super().__init__(list(env_fns))
        self.buf_rews = np.zeros((self.num_envs,), dtype=np.float64)


def make_vec_env(
    factory: Callable[[], gym.Env],
    n_envs: int,
    *,
    backend: str = "subproc",
    envs_per_worker: int = 1,
    address: str | None = None,
) -> VecEnv:
    """``n_envs`` envs built by ``factory`` in ``n_envs / envs_per_worker`` workers of the
    ``backend`` (module docstring); ``backend="subproc"`` with one env per worker is SB3's
    own ``SubprocVecEnv``, as runs made before the other backends used. ``address`` (Ray's
    cluster address; empty or None: a local instance) applies to the ``ray`` backend only."""
    if backend not in BACKENDS:
        raise ValueError(f"backend = {backend!r}: expected one of {list(BACKENDS)}")
    _n_workers(n_envs, envs_per_worker)
    if address and backend != "ray":
        raise ValueError(f"address = {address!r}: only the 'ray' backend connects to a cluster")
    fns = [factory] * n_envs
    if backend == "inprocess":
        return InProcessVecEnv(fns)
    if backend == "ray":
        return RayVecEnv(fns, envs_per_worker, address=address or None)
    if envs_per_worker == 1:
        with worker_environment():  # one BLAS thread per worker (the workers start here)
            return SubprocVecEnv(fns)
    return MultiEnvSubprocVecEnv(fns, envs_per_worker)
