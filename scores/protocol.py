"""Scoring protocols: versioned, hashed data (``scores/protocols/NAME.json``).

A protocol names the tasks of the benchmark (each an env id with its keywords, the number
of episodes and the episode seeds), the policy rate, the keywords an entry may choose
(controller, gait, estimator, ...), the residual modes a learned policy may use and the
bootstrap settings of the score card. Its content hash (SHA-256 of the canonical JSON of
everything but the hash itself and its ``limits``) identifies it in every stored result. A
protocol marked ``frozen`` records its hash in its file and refuses to load if its content
no longer matches it: changing a released protocol means writing a new version (``v2``),
while the old one still loads and still scores.

Limits
======
``"limits": {"policy_call_s": 0.25, "episode_wall_s": 900, "policy_memory_mib": 1024}``
(optional; :class:`Limits` gives these defaults) bound what a submission may cost the
scorer: the CPU time of one policy call in the graph's process (the call may wait
``scores.sandbox.WALL_FACTOR`` times that in wall time for a core, so that a loaded host
fails no episode), the wall time of one episode (from its reset to
its last step, environment included), and the address space of the process that runs an
ONNX graph (``scores.sandbox``; about 180 MiB of it is the interpreter and onnxruntime). An
episode over a budget fails with that reason and scores 0; a graph over the memory cap is
refused at validation. The limits are left out of the hash on purpose: they bound the
scorer's resources and do not change what an episode is, so an episode that finishes within
them is the same episode, with the same metrics, under any limits it passes (``v1``'s hash
is the one recorded before limits existed). The defaults come from measurement on the
2-core development machine: a call of the committed MLP policies takes 40-60 µs in process
and up to 6 ms through the sandbox's pipe with other jobs holding the cores
(``benchmarks/bench_sandbox.py``), and the slowest committed ``v1`` episode took 81 s of
wall (``treadmill_ppo_forces``' first episode: numba compiling, other jobs on the cores;
the median episode takes 2-7 s), so the budgets leave a margin of 40x per call even then,
and 10x per episode.

========  ========  ==============================================================
name      frozen    use
========  ========  ==============================================================
``v1``    yes       the benchmark: the four tasks at their calibrated defaults
                    (docs/envs.md), 64 episodes each (sizing below)
``v2``    yes       ``v1``'s four tasks with the same keywords and episode counts,
                    on fresh seeds (5000-5063), with the task observed and the
                    ``gait_timing`` residual allowed
``smoke`` no        development and tests: short versions of the four tasks, two
                    episodes each (a few seconds per episode)
========  ========  ==============================================================

Observed task
=============
``"observe_task": true`` (optional; absent means false, so the protocols written before it
keep their hashes) appends the task to every observation: task ``i`` of the protocol's
``n`` is wrapped in ``envs.wrappers.TaskObservation(i, n)``, a one-hot of ``n`` values
after the environment's own, so a submission's ``obs_dim`` is the environment's plus ``n``
(``scores.policy.expected_dims``). One policy scored on every task can then act per task,
from the protocol's observation and nothing else; ``training.multitask`` trains with the
same layout (``observe_task``).

Sizing of ``v1``
================
The episodes per task are chosen so that the 95 % intervals of two entries' success rates
separate a 10-point difference near the reference's rates. The reference's rates at the
defaults are 80 % (treadmill), 98 % (stairs), 85 % (rope pulls) and 77 % (rope pulls on
stairs), pooled p ≈ 0.85. Two entries at 0.85 and 0.75 over N pooled episodes have
non-overlapping 95 % intervals when 1.96 (√(0.85·0.15/N) + √(0.75·0.25/N)) ≤ 0.10 (normal
approximation), i.e. N ≥ (1.96 · 0.790 / 0.10)² ≈ 240; with the Wilson intervals the
cards report, from N = 248 on. ``v1`` runs 64 episodes on each of the four tasks
(N = 256; ``tests/scores/test_protocol.py`` checks the separation). Per task the interval
half-width at p = 0.8 is then about 10 points (20-point differences separate per task);
separating 10 points within one task would need about 250 episodes per task, 4× the
budget of about 30 minutes per entry on two cores. One round of the four tasks costs the
reference about 24 s of one core (treadmill 10 s, stairs 3.5 s, rope pulls 5.5 s, rope
pulls on stairs 5 s), so ``v1`` takes about 26 minutes with one worker and 13 with two on
an otherwise idle 2-core machine; ``benchmarks/bench_scores.py`` measures it (with the
machine loaded by other jobs to a load average of 5–7 it projected 34–42 minutes with
one worker and 41 with two, the cores being taken).
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

PROTOCOL_DIR = Path(__file__).resolve().parent / "protocols"
PROTOCOL_FORMAT = "cheetah3-protocol/1"
TASK_NAMES = ("treadmill", "stairs", "rope_pull", "rope_pull_stairs")
"""Every task a protocol may name (``scores.scoring`` has a score for each)."""
TASK_ENV_IDS = {
    "treadmill": ("Cheetah3/Treadmill-v0",),
    "stairs": ("Cheetah3/Stairs-v0",),
    "rope_pull": ("Cheetah3/RopePull-v0",),
    "rope_pull_stairs": ("Cheetah3/RopePull-v0",),
}
"""The project's own env ids each task may run on (``cheetah3_gym.registration``)."""
MAX_PROTOCOL_BYTES = 1024 * 1024
_NAME = re.compile(r"^[A-Za-z0-9][A-Za-z0-9_.\-]{0,63}$")
MAX_SEED = 2**32
"""Seeds are below this (numpy's seeding and SQLite's integers take them)."""
BOOTSTRAP_REPS = (100, 100_000)
"""The range of bootstrap resamples a protocol may ask for."""


class ProtocolError(ValueError):
    """A protocol file that is missing, malformed, or no longer matches its frozen hash (its
    text cleaned of control characters: it may quote the file's)."""

    def __init__(self, message: str):
        from cheetah3_gym.scores.safety import clean_text

        super().__init__(clean_text(str(message)))


@dataclass(frozen=True)
class Task:
    """One task of a protocol: ``episodes`` episodes of ``env_id`` made with ``kwargs``,
    reset with ``seeds[i]``."""

    name: str
    env_id: str
    kwargs: dict[str, Any]
    episodes: int
    seeds: tuple[int, ...]

    def env_kwargs(
        self, entry_kwargs: dict[str, Any] | None = None, policy_rate: float = 50.0
    ) -> dict[str, Any]:
        """Keywords for the environment: the task's, the entry's and the policy rate."""
        kw = dict(self.kwargs)
        kw.update(entry_kwargs or {})
        kw["policy_rate"] = policy_rate
        return {k: tuple(v) if isinstance(v, list) else v for k, v in kw.items()}


@dataclass(frozen=True)
class Limits:
    """What a submission may cost the scorer (module docstring, "Limits")."""

    policy_call_s: float = 0.25
    episode_wall_s: float = 900.0
    policy_memory_mib: int = 1024

    RANGES = {
        "policy_call_s": (1e-3, 60.0),
        "episode_wall_s": (1.0, 86400.0),
        "policy_memory_mib": (256, 65536),
    }


@dataclass(frozen=True)
class Protocol:
    """A scoring protocol (module docstring). ``hash`` is the SHA-256 of its content."""

    name: str
    version: int
    frozen: bool
    description: str
    policy_rate: float
    tasks: tuple[Task, ...]
    entry_keywords: dict[str, tuple]
    residual_modes: tuple[str, ...]
    residual_scale_max: float
    bootstrap: dict[str, Any]
    hash: str
    data: dict[str, Any] = field(repr=False, compare=False, default_factory=dict)
    limits: Limits = field(compare=False, default_factory=Limits)
    observe_task: bool = False
    """Each task's observation ends with its one-hot in the task order (module docstring,
    "Observed task")."""

    @property
    def task_names(self) -> tuple[str, ...]:
        return tuple(t.name for t in self.tasks)

    def task(self, name: str) -> Task:
        for t in self.tasks:
            if t.name == name:
                return t
        raise KeyError(
            f"task {name!r} is not in protocol {self.name!r}: expected one of {list(self.task_names)}"
        )

    @property
    def n_episodes(self) -> int:
        return sum(t.episodes for t in self.tasks)

    def check_entry_kwargs(self, kwargs: dict[str, Any], *, where: str = "entry") -> None:
        """Raise ``ValueError`` unless every keyword is one the protocol lets an entry
        choose, with an allowed value."""
        for key, value in kwargs.items():
            if key not in self.entry_keywords:
                raise ValueError(
                    f"{where}: keyword {key!r:.80} is not one an entry may set under protocol "
                    f"{self.name!r}: expected names from {sorted(self.entry_keywords)}"
                )
            allowed = self.entry_keywords[key]
            if value not in allowed or type(value) is not type(allowed[allowed.index(value)]):
                raise ValueError(
                    f"{where}: {key} = {value!r:.80} is not allowed under protocol "
                    f"{self.name!r}: expected one of {list(allowed)}"
                )


def canonical_json(obj: Any) -> str:
    """The JSON text a hash is taken of: sorted keys, no spaces, floats as Python prints them."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), ensure_ascii=True, allow_nan=False)


HASH_EXCLUDES = ("hash", "limits")
"""Left out of the content hash: the hash itself, and the scorer's resource limits (module
docstring, "Limits")."""


def protocol_hash(data: dict[str, Any]) -> str:
    """SHA-256 (hex) of a protocol's canonical JSON, its ``hash`` and ``limits`` left out."""
    content = {k: v for k, v in data.items() if k not in HASH_EXCLUDES}
    return hashlib.sha256(canonical_json(content).encode()).hexdigest()


def _number(value, where: str, key: str, lo: float, hi: float, *, integer: bool = False) -> float:
    """``value`` as a number in [lo, hi] (an int where ``integer``), else ProtocolError."""
    kinds = (int,) if integer else (int, float)
    ok = isinstance(value, kinds) and not isinstance(value, bool)
    if ok:
        try:
            ok = math.isfinite(value) and lo <= value <= hi
        except OverflowError:
            ok = False
    if not ok:
        kind = "an int" if integer else "a number"
        raise ProtocolError(f"{where}: {key} = {value!r:.80}: expected {kind} in [{lo:g}, {hi:g}]")
    return value


def _limits(value, where: str) -> Limits:
    if value is None:
        return Limits()
    if not isinstance(value, dict) or not set(value) <= set(Limits.RANGES):
        raise ProtocolError(
            f"{where}: limits = {value!r:.200}: expected an object with keys from {sorted(Limits.RANGES)}"
        )
    got = {}
    for key, (lo, hi) in Limits.RANGES.items():
        if key in value:
            integer = key == "policy_memory_mib"
            got[key] = _number(value[key], where, f"limits.{key}", lo, hi, integer=integer)
    return Limits(**got)


def _need(data: dict, key: str, kind, where: str):
    if key not in data:
        raise ProtocolError(f"{where}: missing key {key!r}")
    value = data[key]
    if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
        raise ProtocolError(f"{where}: {key} = {value!r}: expected {getattr(kind, '__name__', kind)}")
    return value


def protocol_from_dict(
    data: dict[str, Any], *, source: str = "<dict>", check_frozen: bool = True
) -> Protocol:
    """Build and validate a :class:`Protocol` from its JSON data.

    A frozen protocol must carry the hash of its content; others get their hash computed."""
    from cheetah3_gym.scores.safety import clean_text

    where = f"protocol {source}"
    if not isinstance(data, dict):
        raise ProtocolError(f"{where}: expected a JSON object, got {type(data).__name__}")
    if data.get("format") != PROTOCOL_FORMAT:
        raise ProtocolError(f"{where}: format = {data.get('format')!r}: expected {PROTOCOL_FORMAT!r}")
    known = {
        "format",
        "name",
        "version",
        "frozen",
        "description",
        "policy_rate",
        "tasks",
        "entry_keywords",
        "residual_modes",
        "residual_scale_max",
        "bootstrap",
        "limits",
        "hash",
        "observe_task",
    }
    unknown = sorted(set(data) - known)
    if unknown:
        raise ProtocolError(f"{where}: unknown keys {unknown}: expected names from {sorted(known)}")
    name = _need(data, "name", str, where)
    if not _NAME.match(name):
        raise ProtocolError(f"{where}: name = {name!r:.80}: expected 1-64 letters, digits, '_', '-' or '.'")
    version = _need(data, "version", int, where)
    _number(version, where, "version", 0, 10**6, integer=True)
    frozen = _need(data, "frozen", bool, where)
    rate = float(_number(_need(data, "policy_rate", (int, float), where), where, "policy_rate", 1.0, 1000.0))
    tasks = []
    for i, td in enumerate(_need(data, "tasks", list, where)):
        tw = f"{where}, task {i}"
        if not isinstance(td, dict) or set(td) != {"name", "env_id", "kwargs", "episodes", "seeds"}:
            raise ProtocolError(f"{tw}: expected an object with keys env_id, episodes, kwargs, name, seeds")
        tname = _need(td, "name", str, tw)
        if tname not in TASK_NAMES:
            raise ProtocolError(f"{tw}: name = {tname!r}: expected one of {list(TASK_NAMES)}")
        env_id = _need(td, "env_id", str, tw)
        if env_id not in TASK_ENV_IDS[tname]:
            raise ProtocolError(
                f"{tw}: env_id = {env_id!r:.80}: task {tname!r} runs on the project's own "
                f"{list(TASK_ENV_IDS[tname])}"
            )
        episodes = _need(td, "episodes", int, tw)
        seeds = _need(td, "seeds", list, tw)
        if (
            episodes < 1
            or len(seeds) != episodes
            or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s < MAX_SEED for s in seeds)
        ):
            raise ProtocolError(
                f"{tw}: expected episodes >= 1 and that many int seeds in [0, 2**32) "
                f"(episodes = {str(episodes):.20}, {len(seeds)} seeds)"
            )
        if len(set(seeds)) != len(seeds):
            raise ProtocolError(f"{tw}: seeds repeat: expected distinct seeds")
        tasks.append(Task(tname, env_id, dict(_need(td, "kwargs", dict, tw)), episodes, tuple(seeds)))
    names = [t.name for t in tasks]
    if not tasks or len(set(names)) != len(names):
        raise ProtocolError(f"{where}: tasks {names}: expected at least one task, each name once")
    ek = _need(data, "entry_keywords", dict, where)
    entry_keywords = {}
    for k, v in ek.items():
        if not isinstance(v, list) or not v:
            raise ProtocolError(
                f"{where}: entry_keywords[{k!r}] = {v!r}: expected a non-empty list of values"
            )
        entry_keywords[k] = tuple(v)
    modes = tuple(_need(data, "residual_modes", list, where))
    if not all(isinstance(m, str) for m in modes):
        raise ProtocolError(f"{where}: residual_modes = {list(modes)!r:.200}: expected a list of names")
    scale_max = float(
        _number(_need(data, "residual_scale_max", (int, float), where), where, "residual_scale_max", 0.0, 1e3)
    )
    bootstrap = dict(_need(data, "bootstrap", dict, where))
    if set(bootstrap) != {"reps", "seed", "confidence"}:
        raise ProtocolError(f"{where}: bootstrap = {bootstrap!r:.200}: expected keys confidence, reps, seed")
    _number(bootstrap["reps"], where, "bootstrap.reps", *BOOTSTRAP_REPS, integer=True)
    _number(bootstrap["seed"], where, "bootstrap.seed", 0, MAX_SEED - 1, integer=True)
    _number(bootstrap["confidence"], where, "bootstrap.confidence", 0.5, 0.999)
    limits = _limits(data.get("limits"), where)
    observe_task = data.get("observe_task", False)
    if not isinstance(observe_task, bool):
        raise ProtocolError(f"{where}: observe_task = {observe_task!r:.80}: expected true or false")
    try:
        computed = protocol_hash(data)
    except ValueError as e:  # a value JSON cannot hold (NaN, infinity)
        raise ProtocolError(f"{where}: {e}") from None
    recorded = data.get("hash")
    if frozen and check_frozen:
        if recorded is None:
            raise ProtocolError(f'{where}: a frozen protocol records its hash: add "hash": "{computed}"')
        if recorded != computed:
            raise ProtocolError(
                f"{where}: frozen protocol {name!r} changed: its content hashes to "
                f"{computed}, not the recorded {recorded}. A released protocol never "
                "changes: write the change as a new version"
            )
    return Protocol(
        name=name,
        version=version,
        frozen=frozen,
        description=clean_text(str(data.get("description", ""))),
        policy_rate=rate,
        tasks=tuple(tasks),
        entry_keywords=entry_keywords,
        residual_modes=modes,
        residual_scale_max=scale_max,
        bootstrap=bootstrap,
        hash=computed,
        data=data,
        limits=limits,
        observe_task=observe_task,
    )


def available_protocols() -> list[str]:
    """Names of the protocols shipped in ``scores/protocols``."""
    return sorted(p.stem for p in PROTOCOL_DIR.glob("*.json"))


def load_protocol(name: str) -> Protocol:
    """The protocol called ``name`` (``v1``, ``smoke``) or stored at the path ``name``
    (a regular JSON file of at most :data:`MAX_PROTOCOL_BYTES`, read as ``scores.safety``
    reads submitted files)."""
    from cheetah3_gym.scores.safety import load_json, read_regular_file

    path = Path(name)
    builtin = name in available_protocols()
    if not builtin and path.is_dir():
        raise ProtocolError(
            f"protocol {name!r}: a folder: expected one of {available_protocols()} or a path to a "
            "protocol JSON file"
        )
    if path.suffix != ".json" or not path.exists():
        if not builtin:
            raise ProtocolError(
                f"protocol {name!r}: no such protocol: expected one of {available_protocols()} "
                "or a path to a protocol JSON file"
            )
        path = PROTOCOL_DIR / f"{name}.json"
    try:
        data = load_json(read_regular_file(path, MAX_PROTOCOL_BYTES, "protocol file"), f"protocol {path}")
    except ValueError as e:
        raise ProtocolError(str(e)) from None
    return protocol_from_dict(data, source=str(path.name))


def check_task_keywords(protocol: Protocol, entry_kwargs: dict[str, Any] | None = None) -> None:
    """Raise ``ProtocolError`` unless every task's keywords (with the entry's) are ones its
    environment accepts: run before the first episode, so that a protocol with a wrong
    keyword is refused at once instead of failing every episode."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    import cheetah3_gym.registration  # noqa: F401  (registers the ids)

    for t in protocol.tasks:
        valid = load_env_creator(gym.spec(t.env_id).entry_point).valid_keywords()
        unknown = sorted(set(t.env_kwargs(entry_kwargs, protocol.policy_rate)) - valid)
        if unknown:
            raise ProtocolError(
                f"protocol {protocol.name!r}, task {t.name!r}: {t.env_id} takes no keyword "
                f"{', '.join(map(repr, unknown))}: expected names from {sorted(valid)}"
            )
