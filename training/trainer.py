"""Residual training with stable-baselines3: run directory, checkpoints, exact resume.

``train(cfg, out_dir)`` trains the residual policy that a resolved configuration
(``training.config``) describes; ``resume(run_dir)`` continues it from its latest
checkpoint. The run directory holds:

=======================  ====================================================================
path                     content
=======================  ====================================================================
``config.toml``          the resolved configuration (``--resume`` reads it back)
``run.json``             package version, git revision, command line, library versions, the
                         training env (task, id, keywords, time limit) and the evaluation env
                         (protocol, task, keywords, held-apart seeds)
``episodes.csv``         every finished training episode: env steps, wall time, length,
                         return, protocol score, success, termination
``evaluations.csv``      every evaluation: env steps, wall time, mean score and its 95 %
                         interval, success rate (``kind`` = ``reference`` for the reference
                         controller on the same seeds); ``evaluations/`` holds each one's
                         episodes (seed, score, metrics)
``tb/``                  TensorBoard: SB3's training scalars, ``episode/return_<term>`` for the
                         env's named reward terms, ``episode/<metric>`` for the episode metrics,
                         ``episode/score``, ``eval/score``, ``eval/success_rate`` (at the
                         evaluation's step); a multi-task run also ``episode/<task>/score``,
                         ``episode/<task>/success``, ``eval/<task>/score`` and
                         ``eval/<task>/success_rate``
``checkpoints/step_N/``  ``model.zip`` (weights and optimiser), ``vecnormalize.pkl``,
                         ``replay_buffer.pkl`` (SAC, latest checkpoint only), ``state.json``
``best/``                the model and normalisation with the best mean evaluation score
``learning_curve.png``   episode score and success rate against env steps and wall time, the
                         reference's level and 95 % band (``training.plot``; a multi-task run:
                         one row per task and the ``all`` row)
=======================  ====================================================================

Exact resume. Checkpoints fall on rollout boundaries (after an update, before the next
rollout), every ``checkpoint_every`` steps. At each checkpoint every training env is reset
with a seed drawn from (run seed, checkpoint index, env index), both in a run that goes on
and in one resumed there; the checkpoint stores the weights, optimiser state, observation
and return statistics, the replay buffer (SAC), the random states of torch, NumPy, Python
and the action space, the counters and the evaluation state. A run resumed from checkpoint
N therefore continues bit for bit as the uninterrupted run did after N (with the same total
``timesteps``; schedules depend on it). An episode running at a checkpoint is cut there
(SB3 bootstraps its value at the cut like any truncation; it is not logged).

Determinism: CPU, one torch thread, env workers seeded as above (every backend of
``training.vecenv`` gives the same episodes for the same seeds); the same
configuration gives the same weights and the same ``episodes.csv`` (wall times aside).
"""

from __future__ import annotations

import csv
import json
import math
import os
import platform
import random
import shutil
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

from cheetah3_gym.files import write_atomic
from cheetah3_gym.training.config import ConfigError, algorithm_class, dump_toml, read_toml, validate
from cheetah3_gym.training.environment import (
    ENV_IDS,
    MULTI,
    EnvFactory,
    Evaluator,
    evaluation_tasks,
    protocol_seeds,
    protocol_task_name,
)

EVAL_FIELDS = (
    "env_steps",
    "wall_s",
    "kind",
    "task",
    "n",
    "score_mean",
    "score_ci_low",
    "score_ci_high",
    "success_rate",
)
REFERENCE_IGNORES = ("residual", "residual_scale")
"""Evaluation keywords that ``--reference-from`` does not compare: the reference evaluation
acts with the zero residual, the reference controller in every mode and at every scale."""
REPO_ROOT = Path(__file__).resolve().parents[1]


# ------------------------------------------------------------------------------------------
def package_version() -> str:
    try:
        from importlib.metadata import version

        return version("cheetah3-gym")
    except Exception:  # noqa: BLE001  (not installed: read pyproject)
        import tomllib

        with open(REPO_ROOT / "pyproject.toml", "rb") as fh:
            return tomllib.load(fh)["project"]["version"]


def git_revision() -> dict:
    """``{"commit": sha or None, "dirty": bool or None}`` of the source tree."""
    try:
        sha = subprocess.run(
            ["git", "rev-parse", "HEAD"],
            cwd=REPO_ROOT,
            capture_output=True,
            text=True,
            timeout=10,
            check=True,
        ).stdout.strip()
        dirty = bool(
            subprocess.run(
                ["git", "status", "--porcelain", "--untracked-files=no"],
                cwd=REPO_ROOT,
                capture_output=True,
                text=True,
                timeout=10,
            ).stdout.strip()
        )
        return {"commit": sha, "dirty": dirty}
    except (OSError, subprocess.SubprocessError):
        return {"commit": None, "dirty": None}


def mean_ci(values) -> tuple[float, float, float]:
    """Mean and its 95 % normal-approximation interval."""
    v = np.asarray([x for x in values if x is not None and math.isfinite(x)], dtype=float)
    if v.size == 0:
        return (math.nan, math.nan, math.nan)
    m = float(v.mean())
    h = 1.96 * float(v.std(ddof=1)) / math.sqrt(v.size) if v.size > 1 else 0.0
    return m, m - h, m + h


def boundary_seeds(seed: int, index: int, n_envs: int) -> list[int]:
    """Reset seeds of the training envs at checkpoint boundary ``index``."""
    return [
        int(np.random.SeedSequence([seed, index, i]).generate_state(1)[0] & 0x7FFFFFFF) for i in range(n_envs)
    ]


def _rng_state(model) -> dict:
    import torch

    np_state = np.random.get_state()
    py_state = random.getstate()
    return {
        "torch": torch.get_rng_state().tolist(),
        "numpy": [np_state[0], np_state[1].tolist(), int(np_state[2]), int(np_state[3]), float(np_state[4])],
        "python": [py_state[0], list(py_state[1]), py_state[2]],
        "action_space": model.action_space.np_random.bit_generator.state,
    }


def _set_rng_state(model, state: dict) -> None:
    import torch

    torch.set_rng_state(torch.tensor(state["torch"], dtype=torch.uint8))
    n = state["numpy"]
    np.random.set_state((n[0], np.asarray(n[1], dtype=np.uint32), n[2], n[3], n[4]))
    p = state["python"]
    random.setstate((p[0], tuple(p[1]), p[2]))
    model.action_space.np_random.bit_generator.state = state["action_space"]


# ------------------------------------------------------------------------------------------
def _policy_kwargs(cfg: dict) -> dict:
    import torch.nn as nn

    pol = cfg["policy"]
    act = {"tanh": nn.Tanh, "relu": nn.ReLU, "elu": nn.ELU}[pol.get("activation", "tanh")]
    arch = list(pol.get("net_arch", [64, 64]))
    kw: dict[str, Any] = {"activation_fn": act}
    if cfg["algorithm"] == "ppo":
        kw["net_arch"] = {"pi": arch, "vf": arch}
        if "log_std_init" in pol:
            kw["log_std_init"] = float(pol["log_std_init"])
    else:
        kw["net_arch"] = arch
    return kw


def model_class(algorithm: str):
    """The SB3 class of an algorithm (SAC: ``ResidualSAC``)."""
    return algorithm_class(algorithm)


def _zero_init(model, cfg: dict) -> None:
    """Mean action exactly 0 at the start (the residual starts as the reference
    controller); SAC's log-std head starts at ``log_std_init`` for every input."""
    import torch

    pol = cfg["policy"]
    with torch.no_grad():
        if cfg["algorithm"] == "ppo":
            if pol.get("zero_init_action", True):
                model.policy.action_net.weight.zero_()
                model.policy.action_net.bias.zero_()
        else:
            actor = model.policy.actor
            if pol.get("zero_init_action", True):
                actor.mu.weight.zero_()
                actor.mu.bias.zero_()
            if "log_std_init" in pol:
                actor.log_std.weight.zero_()
                actor.log_std.bias.fill_(float(pol["log_std_init"]))
        # The target critic follows the (unchanged) critic; the actor has no target.


class Trainer:
    """One training run (module docstring). Use ``train`` / ``resume``."""

    def __init__(
        self,
        cfg: dict,
        run_dir: Path,
        *,
        progress: bool = True,
        verbose: int = 0,
        reference_from: str | Path | None = None,
    ):
        self.cfg = cfg
        self.reference_from = None if reference_from is None else Path(reference_from)
        self.run_dir = Path(run_dir)
        self.progress = progress
        self.verbose = verbose
        run = cfg["run"]
        self.seed = int(run["seed"])
        self.n_envs = int(run["n_envs"])
        self.env_kwargs = dict(cfg["env"])
        self.task = cfg["task"]
        self.algorithm = cfg["algorithm"]
        self.resets = 0
        self.next_eval = 0
        self.next_checkpoint = int(run["checkpoint_every"])
        self.best_score = -math.inf
        self.wall_offset = 0.0
        self.resumed_at: int | None = None
        self.model = None
        self.evaluator: Evaluator | None = None
        self._t0 = time.perf_counter()

    # -- files ---------------------------------------------------------------------------
    @property
    def checkpoint_dir(self) -> Path:
        return self.run_dir / "checkpoints"

    def wall_s(self) -> float:
        return self.wall_offset + (time.perf_counter() - self._t0)

    def _append(self, name: str, fields, row: dict) -> None:
        path = self.run_dir / name
        new = not path.exists()
        with open(path, "a", newline="") as fh:
            w = csv.DictWriter(fh, fieldnames=fields)
            if new:
                w.writeheader()
            w.writerow({k: row.get(k) for k in fields})

    def _rows(self, name: str) -> int:
        path = self.run_dir / name
        if not path.exists():
            return 0
        with open(path, newline="") as fh:
            return max(0, sum(1 for _ in fh) - 1)

    def _truncate(self, name: str, rows: int) -> None:
        path = self.run_dir / name
        if not path.exists():
            return
        with open(path, newline="") as fh:
            lines = fh.readlines()
        write_atomic(path, "".join(lines[: rows + 1]))

    # -- environments ----------------------------------------------------------------------
    def make_venv(self):
        """The training envs (``training.vecenv.make_vec_env``: the run's ``backend``,
        ``envs_per_worker`` and ``address``) under ``VecNormalize``."""
        from stable_baselines3.common.vec_env import VecNormalize

        from cheetah3_gym.training.vecenv import make_vec_env

        run = self.cfg["run"]
        factory = EnvFactory(self.task, self.env_kwargs, run["episode_steps"] or None)
        venv = make_vec_env(
            factory,
            self.n_envs,
            backend=run["backend"],
            envs_per_worker=run["envs_per_worker"],
            address=run["address"] or None,
        )
        norm = self.cfg["normalize"]
        gamma = float(self.cfg["algo"].get("gamma", 0.99))
        return VecNormalize(
            venv,
            training=True,
            norm_obs=norm.get("norm_obs", True),
            norm_reward=norm.get("norm_reward", True),
            clip_obs=norm.get("clip_obs", 10.0),
            clip_reward=norm.get("clip_reward", 10.0),
            gamma=gamma,
        )

    def do_reset(self) -> None:
        """Reset every training env with this boundary's seeds (module docstring)."""
        model = self.model
        venv = model.get_env()
        inner = venv.unwrapped
        # VecEnv.seed(int) seeds env i with seed + i; the seeds for the next reset() are
        # kept in ``_seeds`` (stable-baselines3 >= 2.0), set here one per env.
        if not hasattr(inner, "_seeds"):
            raise RuntimeError("this stable-baselines3 VecEnv keeps no per-env reset seeds (_seeds)")
        inner._seeds = boundary_seeds(self.seed, self.resets, self.n_envs)
        self.resets += 1
        obs = venv.reset()
        model._last_obs = obs
        model._last_episode_starts = np.ones((self.n_envs,), dtype=bool)
        if model._vec_normalize_env is not None:
            model._last_original_obs = model._vec_normalize_env.get_original_obs()
        self.callback.clear_episodes()

    # -- evaluation ------------------------------------------------------------------------
    def setup_evaluation(self) -> None:
        run = self.cfg["run"]
        self.eval_tasks, self.eval_kwargs = evaluation_tasks(self.task, self.env_kwargs, run["eval_protocol"])
        self.eval_task = MULTI if self.task == MULTI else self.eval_tasks[0]
        self.eval_seeds = list(range(run["eval_seed"], run["eval_seed"] + run["eval_episodes"]))
        clash = sorted(set(self.eval_seeds) & protocol_seeds())
        if clash:
            raise ConfigError(
                f"[run] eval_seed = {run['eval_seed']}: evaluation seeds {clash[:5]} are "
                "scoring seeds of a protocol; choose seeds held apart from them"
            )

    def evaluator_(self) -> Evaluator:
        if self.evaluator is None:
            steps = self.cfg["run"]["eval_max_steps"] or None
            workers = self.cfg["run"]["eval_workers"] or self.n_envs
            if self.progress and workers > 1:  # like the training envs, these take a while
                print(f"cheetah3 train: starting {workers} evaluation environments", file=sys.stderr)
            self.evaluator = Evaluator(
                self.task,
                self.eval_tasks,
                self.eval_kwargs,
                self.eval_seeds,
                workers,
                steps,
                progress=self.progress,
            )
        return self.evaluator

    def evaluation_policy(self):
        """The current policy as the scorer will run it once exported: the graph that
        ``cheetah3 export`` writes for this model and normalisation (``training.onnx_graph.
        build_onnx``), run by ``scores.policy.InProcessPolicy`` (float32 rows, the scorer's
        session options, float64 clipping). A training evaluation then runs, bit for bit,
        the episodes that ``cheetah3 score`` runs for the exported policy on the same seeds.
        The torch policy (``model.predict``) gives the same actions only to about 1e-7, and
        on these tasks that is enough to turn an episode's outcome: model selection must
        see what the leaderboard will see."""
        from cheetah3_gym.scores.policy import InProcessPolicy
        from cheetah3_gym.training.onnx_graph import build_onnx

        venv = self.model.get_env()
        graph = build_onnx(self.model, venv, self.algorithm).SerializeToString()
        space = self.model.action_space
        return InProcessPolicy(graph, space.low, space.high)

    def evaluate(self, kind: str) -> dict:
        """Run the held-apart evaluation episodes; append one ``evaluations.csv`` row per
        task and, for several tasks, an ``all`` row (the mean of the task means, the
        protocol's equal weighting of tasks, with its 95 % interval from the per-task
        standard errors); return the overall row with the episodes."""
        step = int(self.model.num_timesteps)
        label = f"evaluation ({'reference' if kind == 'reference' else 'policy'}, step {step:,})"
        if kind == "reference":
            records = self.evaluator_().run(None, label=label)
        else:
            act = self.evaluation_policy()
            records = self.evaluator_().run(act, label=label)
        rows = []
        for name in self.eval_tasks:
            rec = [r for r in records if r["task"] == name]
            m, lo, hi = mean_ci([r["score"] for r in rec])
            rows.append(
                {
                    "env_steps": step,
                    "wall_s": round(self.wall_s(), 3),
                    "kind": kind,
                    "task": name,
                    "n": len(rec),
                    "score_mean": m,
                    "score_ci_low": lo,
                    "score_ci_high": hi,
                    "success_rate": float(np.mean([bool(r.get("success")) for r in rec])),
                }
            )
        if len(rows) == 1:
            out = dict(rows[0])
        else:
            means = np.array([r["score_mean"] for r in rows])
            half = np.array([(r["score_ci_high"] - r["score_ci_low"]) / 2 for r in rows])
            m = float(means.mean())
            h = float(np.sqrt(np.sum(half**2)) / len(rows))
            out = dict(
                rows[0],
                task="all",
                n=len(records),
                score_mean=m,
                score_ci_low=m - h,
                score_ci_high=m + h,
                success_rate=float(np.mean([r["success_rate"] for r in rows])),
            )
            rows.append(out)
        for row in rows:
            self._append("evaluations.csv", EVAL_FIELDS, row)
        # Every evaluation's episodes (task, seed, score, metrics), for looking at them later.
        ev_dir = self.run_dir / "evaluations"
        ev_dir.mkdir(exist_ok=True)
        write_atomic(ev_dir / f"{kind}_step_{step:010d}.json", json.dumps(records, indent=1, default=str))
        out["episodes"] = records
        out["tasks"] = rows[:-1] if len(rows) > 1 else rows
        if kind == "policy":
            out["paired"] = self._paired(records)
            self._log_evaluation(out)
        return out

    def _evaluation_env(self) -> dict:
        """What decides the evaluation's episodes: protocol, tasks, env keywords, seeds."""
        return {
            "protocol": self.cfg["run"]["eval_protocol"],
            "task": self.eval_task,
            "tasks": self.eval_tasks,
            "kwargs": self.eval_kwargs,
            "seeds": self.eval_seeds,
            "max_episode_steps": self.cfg["run"]["eval_max_steps"] or None,
        }

    def reference_source(self, other: Path) -> tuple[dict, list[dict]]:
        """The step-0 reference evaluation of another run, where it is this run's too.

        The reference's evaluation depends on the evaluation settings (protocol, tasks,
        env keywords, seeds) and the simulator stack, not on the training seed, the learner
        or the residual's mode and scale (``REFERENCE_IGNORES``), so the runs of a recipe, and
        of recipes with the same evaluation, share one (each costs every evaluation episode
        of the reference controller). Refused, naming the first difference, unless the other
        run's ``run.json`` records the same evaluation settings, package version and
        versions of Python, gymnasium, MuJoCo and NumPy. Returns its ``reference.json``
        and episodes; checked before the run starts its environments."""
        import gymnasium
        import mujoco

        src = Path(other)
        paths = [
            src / "run.json",
            src / "reference.json",
            src / "evaluations" / "reference_step_0000000000.json",
        ]
        for p in paths:
            if not p.exists():
                raise ConfigError(
                    f"--reference-from {str(src)!r}: no {p.name} there (a run with a step-0 evaluation?)"
                )
        info = json.loads(paths[0].read_text())
        mine = json.loads(json.dumps(self._evaluation_env(), default=str))
        theirs = info.get("evaluation_env") or {}  # both fresh from JSON: trimmed in place
        for env in (mine, theirs):  # REFERENCE_IGNORES: the reference acts with the zero residual
            for key in REFERENCE_IGNORES:
                (env.get("kwargs") or {}).pop(key, None)
        for key in mine:
            if theirs.get(key) != mine[key]:
                raise ConfigError(
                    f"--reference-from {str(src)!r}: its evaluation {key} is {theirs.get(key)!r}, "
                    f"this run's is {mine[key]!r}"
                )
        here = {
            "version": package_version(),
            "python": platform.python_version(),
            "gymnasium": gymnasium.__version__,
            "mujoco": mujoco.__version__,
            "numpy": np.__version__,
        }
        recorded = dict(info.get("versions") or {}, version=info.get("version"))
        for key, v in here.items():
            if recorded.get(key) != v:
                raise ConfigError(
                    f"--reference-from {str(src)!r}: it ran with {key} {recorded.get(key)!r}, "
                    f"this run has {v!r}"
                )
        return json.loads(paths[1].read_text()), json.loads(paths[2].read_text())

    def reuse_reference(self, other: Path) -> dict:
        """``reference_source``'s evaluation as this run's step-0 reference evaluation: its
        rows appended to ``evaluations.csv`` at this run's wall time, its episodes copied,
        and the result (written to ``reference.json``) naming where it came from."""
        src = Path(other)
        ref, records = self.reference_source(src)
        wall = round(self.wall_s(), 3)
        rows = [dict(r, wall_s=wall) for r in ref["tasks"]] + (
            [dict(ref, wall_s=wall)] if len(ref["tasks"]) > 1 else []
        )
        for row in rows:
            self._append("evaluations.csv", EVAL_FIELDS, {k: row[k] for k in EVAL_FIELDS})
        ev_dir = self.run_dir / "evaluations"
        ev_dir.mkdir(exist_ok=True)
        write_atomic(ev_dir / "reference_step_0000000000.json", json.dumps(records, indent=1, default=str))
        if self.progress:
            print(f"cheetah3 train: the step-0 reference evaluation is {str(src)!r}'s", file=sys.stderr)
        out = {k: v for k, v in ref.items() if k not in ("episodes", "tasks")}
        return dict(
            out,
            wall_s=wall,
            episodes=records,
            tasks=rows[:-1] if len(rows) > 1 else rows,
            reused_from=str(src),
        )

    def _paired(self, records: list[dict]) -> list[dict] | None:
        """The evaluation against the reference's on the same (task, seed) episodes
        (``training.compare.paired_rows``), or None where the run has no reference
        evaluation. The ranking of evaluations is the same as by their mean score (the
        reference term is common to all); the paired interval says whether the selected
        model is apart from the reference on these seeds."""
        from cheetah3_gym.training.compare import paired_rows

        path = self.run_dir / "evaluations" / "reference_step_0000000000.json"
        if not path.exists():
            return None
        return paired_rows(records, json.loads(path.read_text()))

    def _log_evaluation(self, result: dict) -> None:
        """``eval/score`` and ``eval/success_rate`` (multi-task: also ``eval/<task>/...``)
        to TensorBoard at the evaluation's own step. SB3 dumps its records after the next
        rollout, one rollout later; the dump here writes them now (with the last update's
        ``train/`` values, which belong to this step too)."""
        log = self.model.logger
        log.record("eval/score", result["score_mean"])
        log.record("eval/success_rate", result["success_rate"])
        if len(result["tasks"]) > 1:
            for row in result["tasks"]:
                log.record(f"eval/{row['task']}/score", row["score_mean"])
                log.record(f"eval/{row['task']}/success_rate", row["success_rate"])
        paired = result.get("paired") or []
        for row in paired:  # one task: one row; several: each task's and the "all" row
            multi_row = len(paired) > 1 and row["task"] != "all"
            log.record(f"eval/{row['task']}/paired_diff" if multi_row else "eval/paired_diff", row["diff"])
        log.dump(int(result["env_steps"]))

    def _eval_policy(self) -> None:
        result = self.evaluate("policy")
        if result["score_mean"] > self.best_score:
            self.best_score = result["score_mean"]
            self._save_best(result)

    def _save_best(self, result: dict) -> None:
        tmp = self.run_dir / ".best.tmp"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        self.model.save(tmp / "model.zip")
        self.model.get_env().save(str(tmp / "vecnormalize.pkl"))
        (tmp / "eval.json").write_text(json.dumps(result, indent=1, default=str))
        best = self.run_dir / "best"
        old = self.run_dir / ".best.old"
        shutil.rmtree(old, ignore_errors=True)
        if best.exists():
            os.replace(best, old)
        os.replace(tmp, best)
        shutil.rmtree(old, ignore_errors=True)

    # -- checkpoints -----------------------------------------------------------------------
    def save_checkpoint(self) -> Path:
        model = self.model
        n = int(model.num_timesteps)
        self.checkpoint_dir.mkdir(exist_ok=True)
        final = self.checkpoint_dir / f"step_{n:010d}"
        tmp = self.checkpoint_dir / f".tmp_step_{n:010d}"
        shutil.rmtree(tmp, ignore_errors=True)
        tmp.mkdir()
        model.save(tmp / "model.zip")
        model.get_env().save(str(tmp / "vecnormalize.pkl"))
        if self.algorithm == "sac":
            model.save_replay_buffer(tmp / "replay_buffer.pkl")
        state = {
            "num_timesteps": n,
            "resets": self.resets,
            "next_eval": self.next_eval,
            "next_checkpoint": self.next_checkpoint,
            "best_score": self.best_score,
            "wall_s": self.wall_s(),
            "episodes_rows": self._rows("episodes.csv"),
            "evaluations_rows": self._rows("evaluations.csv"),
            "rng": _rng_state(model),
        }
        (tmp / "state.json").write_text(json.dumps(state))
        shutil.rmtree(final, ignore_errors=True)
        os.replace(tmp, final)
        keep = int(self.cfg["run"]["keep_checkpoints"])
        ckpts = list_checkpoints(self.run_dir)
        for old in ckpts[:-keep]:
            shutil.rmtree(old, ignore_errors=True)
        for old in ckpts[:-1]:
            (old / "replay_buffer.pkl").unlink(missing_ok=True)
        return final

    def on_boundary(self) -> None:
        """At a rollout boundary: evaluate and checkpoint when due (then reset the envs)."""
        n = int(self.model.num_timesteps)
        if n == self.resumed_at:
            return
        run = self.cfg["run"]
        if run["eval_every"] and n >= self.next_eval:
            self.next_eval = (n // run["eval_every"] + 1) * run["eval_every"]
            self._eval_policy()
        if n >= self.next_checkpoint:
            every = run["checkpoint_every"]
            self.next_checkpoint = (n // every + 1) * every
            self.save_checkpoint()
            self.do_reset()

    # -- the run -----------------------------------------------------------------------------
    def _write_run_json(self, argv: list[str] | None) -> None:
        import gymnasium
        import mujoco
        import stable_baselines3
        import torch

        info = {
            "package": "cheetah3-gym",
            "version": package_version(),
            "git": git_revision(),
            "command": argv,
            "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "task": self.task,
            "algorithm": self.algorithm,
            "training_env": {
                "task": self.task,
                "env_id": ENV_IDS[self.task],
                "kwargs": self.env_kwargs,
                "max_episode_steps": self.cfg["run"]["episode_steps"] or None,
                "protocol_task": protocol_task_name(self.task, self.env_kwargs),
                "n_envs": self.n_envs,
                "vec_env": (
                    f"{type(self.model.get_env().venv).__name__} + VecNormalize (backend "
                    f"{self.cfg['run']['backend']}, {self.cfg['run']['envs_per_worker']} env(s) per worker)"
                ),
            },
            "evaluation_env": self._evaluation_env() if self.cfg["run"]["eval_every"] else None,
            "versions": {
                "python": platform.python_version(),
                "torch": torch.__version__,
                "stable_baselines3": stable_baselines3.__version__,
                "gymnasium": gymnasium.__version__,
                "mujoco": mujoco.__version__,
                "numpy": np.__version__,
            },
            "torch_threads": torch.get_num_threads(),
            "cpu_count": os.cpu_count(),
        }
        if self.reference_from is not None:
            info["reference_from"] = str(self.reference_from)
        path = self.run_dir / "run.json"
        if path.exists():
            old = json.loads(path.read_text())
            info["resumed"] = old.get("resumed", []) + [
                {"command": argv, "at": info["created"], "git": info["git"]}
            ]
            for k in ("created", "command", "git"):
                info[k] = old[k]
        write_atomic(path, json.dumps(info, indent=1, default=str))

    def _configure(self) -> None:
        import torch
        from stable_baselines3.common.logger import configure

        torch.set_num_threads(1)
        fmts = ["tensorboard"] + (["stdout"] if self.verbose else [])
        self.model.set_logger(configure(str(self.run_dir / "tb"), fmts))

    def run(self, argv: list[str] | None, resume: bool) -> Path:
        import torch

        from cheetah3_gym.training.callbacks import TrainingCallback
        from cheetah3_gym.training.progress import ProgressBar

        torch.set_num_threads(1)
        cfg, run = self.cfg, self.cfg["run"]
        self.run_dir.mkdir(parents=True, exist_ok=True)
        if self.progress:  # the environments take a while to start (processes, imports)
            print(
                f"cheetah3 train: {'resuming' if resume else 'training'} {self.task} with "
                f"{self.algorithm.upper()} in {self.run_dir}: starting {self.n_envs} environment"
                f"{'s' if self.n_envs > 1 else ''}",
                file=sys.stderr,
            )
        if run["eval_every"]:
            self.setup_evaluation()
        if self.reference_from is not None and not resume:
            if not run["eval_every"]:
                raise ConfigError("--reference-from: this run has no evaluations ([run] eval_every = 0)")
            self.reference_source(self.reference_from)  # refused here, before the envs start
        self.callback = TrainingCallback(self)
        # Bad env keywords or values fail here, with the env's own message, not in a worker.
        EnvFactory(self.task, self.env_kwargs, monitor=False)().close()
        venv = self.make_venv()
        try:
            cls = model_class(self.algorithm)
            if resume:
                ckpt = list_checkpoints(self.run_dir)[-1]
                state = json.loads((ckpt / "state.json").read_text())
                from stable_baselines3.common.vec_env import VecNormalize

                venv = VecNormalize.load(str(ckpt / "vecnormalize.pkl"), venv.venv)
                venv.training = True
                self.model = cls.load(ckpt / "model.zip", env=venv, device="cpu")
                if self.algorithm == "sac":
                    self.model.load_replay_buffer(ckpt / "replay_buffer.pkl")
                _set_rng_state(self.model, state["rng"])
                self.resets, self.next_eval = state["resets"], state["next_eval"]
                self.next_checkpoint, self.best_score = state["next_checkpoint"], state["best_score"]
                self.wall_offset = state["wall_s"]
                self.resumed_at = state["num_timesteps"]
                self._truncate("episodes.csv", state["episodes_rows"])
                self._truncate("evaluations.csv", state["evaluations_rows"])
                for stale in list_checkpoints(self.run_dir):
                    if stale.name > ckpt.name:
                        shutil.rmtree(stale, ignore_errors=True)
            else:
                write_atomic(self.run_dir / "config.toml", dump_toml(cfg))
                self.model = cls(
                    "MlpPolicy",
                    venv,
                    seed=self.seed,
                    device="cpu",
                    verbose=0,
                    policy_kwargs=_policy_kwargs(cfg),
                    **cfg["algo"],
                )
                _zero_init(self.model, cfg)
            self._write_run_json(argv)
            self._configure()
            self._t0 = time.perf_counter()
            if not resume and run["eval_every"]:
                if self.reference_from is None:
                    ref = self.evaluate("reference")
                else:
                    ref = self.reuse_reference(self.reference_from)
                (self.run_dir / "reference.json").write_text(json.dumps(ref, indent=1, default=str))
                if cfg["policy"].get("zero_init_action", True):
                    # The zero residual is the reference controller, action for action.
                    ref = dict(ref, kind="policy")
                    for row in ref["tasks"] + ([ref] if len(ref["tasks"]) > 1 else []):
                        self._append("evaluations.csv", EVAL_FIELDS, dict(row, kind="policy"))
                    self.best_score = ref["score_mean"]
                    self._save_best(ref)
                    self._log_evaluation(ref)
                else:
                    self._eval_policy()
                self.next_eval = run["eval_every"]
            remaining = int(run["timesteps"]) - int(self.model.num_timesteps)
            if remaining > 0:
                # Never let learn() reset the envs itself: do_reset (on training start) does.
                if self.model._last_obs is None:
                    self.model._last_obs = np.zeros((self.n_envs,) + venv.observation_space.shape)
                end = self._end_of_training()
                # The bar first: it is drawn at the boundary before an evaluation there.
                callbacks = [ProgressBar(end, desc=f"training {self.task}")] if self.progress else []
                callbacks.append(self.callback)
                self.model.learn(
                    remaining,
                    callback=callbacks,
                    reset_num_timesteps=False,
                    log_interval=1,
                )
            # The end is a boundary like the others (so that a resume from it continues
            # as the boundary would have): evaluate and checkpoint unless just done.
            n = int(self.model.num_timesteps)
            if run["eval_every"] and self._last_eval_step() != n:
                self.next_eval = max(self.next_eval, (n // run["eval_every"] + 1) * run["eval_every"])
                self._eval_policy()
            if not (self.checkpoint_dir / f"step_{n:010d}").exists():
                every = run["checkpoint_every"]
                self.next_checkpoint = max(self.next_checkpoint, (n // every + 1) * every)
                self.save_checkpoint()
            self.model.logger.dump(n)
        finally:
            venv.close()
            if self.evaluator is not None:
                self.evaluator.close()
        from cheetah3_gym.training.plot import plot_learning_curve

        plot_learning_curve(self.run_dir)
        return self.run_dir

    def _end_of_training(self) -> int | None:
        """The step this run stops at (``training.progress.end_of_training``): the learn()
        total stays the configured ``timesteps`` (its schedules, and so exact resume, depend
        on it), and a run that will go past it says so once, on stderr."""
        from cheetah3_gym.training.progress import end_of_training, rollout_steps

        timesteps = int(self.cfg["run"]["timesteps"])
        end = end_of_training(self.model, timesteps)
        if end is not None and end != timesteps:
            size, n = rollout_steps(self.model), int(self.model.n_envs)
            print(
                f"cheetah3 train: {self.algorithm.upper()} collects whole rollouts of {size:,} steps "
                f"({size // n:,} per env × {n} env{'s' if n > 1 else ''}): "
                f"the run stops at {end:,} steps, not at timesteps = {timesteps:,}",
                file=sys.stderr,
            )
        return end

    def _last_eval_step(self) -> int | None:
        path = self.run_dir / "evaluations.csv"
        if not path.exists():
            return None
        with open(path, newline="") as fh:
            rows = [r for r in csv.DictReader(fh) if r["kind"] == "policy"]
        return int(rows[-1]["env_steps"]) if rows else None


def list_checkpoints(run_dir: Path) -> list[Path]:
    d = Path(run_dir) / "checkpoints"
    if not d.is_dir():
        return []
    return sorted(
        p for p in d.iterdir() if p.is_dir() and p.name.startswith("step_") and (p / "state.json").exists()
    )


def _duration(seconds: float) -> str:
    s = int(round(seconds))
    if s < 60:
        return f"{s} s"
    if s < 3600:
        return f"{s // 60} min {s % 60:02d} s"
    return f"{s // 3600} h {s % 3600 // 60:02d} min"


def run_summary(run_dir: str | Path) -> str:
    """One line on a run from its files: steps, wall time (resumed sessions added up,
    evaluations included), steps/s, the best policy evaluation with its 95 % interval and
    step (over all tasks for a multi-task run), the reference's on the same seeds, and the
    run directory."""
    d = Path(run_dir)
    ckpts = list_checkpoints(d)
    parts = []
    if ckpts:
        state = json.loads((ckpts[-1] / "state.json").read_text())
        n, wall = int(state["num_timesteps"]), float(state["wall_s"])
        rate = f" ({n / wall:.1f} steps/s)" if wall > 0 else ""
        parts.append(f"{n:,} steps in {_duration(wall)}{rate}, evaluations included")
    path = d / "evaluations.csv"
    rows = []
    if path.exists():
        with open(path, newline="") as fh:
            rows = list(csv.DictReader(fh))
    if any(r.get("task") == "all" for r in rows):
        rows = [r for r in rows if r["task"] == "all"]
    policy = [r for r in rows if r["kind"] == "policy"]
    if policy:
        best = max(policy, key=lambda r: float(r["score_mean"]))
        text = (
            f"best evaluation {float(best['score_mean']):.1f} [{float(best['score_ci_low']):.1f}, "
            f"{float(best['score_ci_high']):.1f}] at step {int(best['env_steps']):,}"
        )
        ref = [r for r in rows if r["kind"] == "reference"]
        if ref:
            r = ref[0]
            text += (
                f" (reference {float(r['score_mean']):.1f} [{float(r['score_ci_low']):.1f}, "
                f"{float(r['score_ci_high']):.1f}])"
            )
        ev = d / "evaluations"
        pol_json = ev / f"policy_step_{int(best['env_steps']):010d}.json"
        ref_json = ev / "reference_step_0000000000.json"
        if pol_json.exists() and ref_json.exists():
            from cheetah3_gym.training.compare import paired_rows

            row = paired_rows(json.loads(pol_json.read_text()), json.loads(ref_json.read_text()))[-1]
            text += (
                f", paired difference {row['diff']:+.1f} [{row['diff_low']:+.1f}, {row['diff_high']:+.1f}]"
            )
        parts.append(text)
    parts.append(f"run in {d}")
    return "cheetah3 train: " + "; ".join(parts)


def train(
    cfg: dict,
    out_dir: str | Path,
    *,
    argv: list[str] | None = None,
    progress: bool = True,
    verbose: int = 0,
    reference_from: str | Path | None = None,
) -> Path:
    """Train a new run into ``out_dir`` (which must not hold a run already); with
    ``reference_from``, its step-0 reference evaluation is that run's
    (``Trainer.reuse_reference``)."""
    out = Path(out_dir)
    if (out / "config.toml").exists():
        raise ConfigError(
            f"--out {str(out)!r} already holds a run: use --resume {str(out)!r} to continue "
            "it, or choose another directory"
        )
    validate(cfg)
    trainer = Trainer(cfg, out, progress=progress, verbose=verbose, reference_from=reference_from)
    return trainer.run(argv, resume=False)


def resume(
    run_dir: str | Path,
    *,
    timesteps: int | None = None,
    argv: list[str] | None = None,
    progress: bool = True,
    verbose: int = 0,
) -> Path:
    """Continue a run from its latest checkpoint (to ``timesteps`` in all, default the run's own)."""
    d = Path(run_dir)
    if not (d / "config.toml").exists():
        raise ConfigError(f"--resume {str(d)!r}: not a run directory (no config.toml)")
    if not list_checkpoints(d):
        raise ConfigError(f"--resume {str(d)!r}: the run has no checkpoint yet")
    cfg = validate(read_toml(d / "config.toml"))
    if timesteps is not None:
        cfg["run"]["timesteps"] = int(timesteps)
        write_atomic(d / "config.toml", dump_toml(cfg))
    return Trainer(cfg, d, progress=progress, verbose=verbose).run(argv, resume=True)


if __name__ == "__main__":  # pragma: no cover
    sys.exit("use: cheetah3 train ...")
