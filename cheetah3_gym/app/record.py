"""A policy's episode on the robot's bus: :class:`LcmRecord`, a Gymnasium wrapper that
writes every episode of any task (treadmill, stairs, rope pull, flat) as an LCM event log
(``cheetah3 plot`` and ``cheetah3 replay --video`` read it) and/or publishes it live on an
LCM URL, with the channels of ``cheetah3 run --log`` (``cheetah3_gym.app.bus``)::

    env = LcmRecord(gym.make("Cheetah3/Stairs-v0"), "stairs_{episode}.lcmlog")

It lives here and not in ``envs``: the encoder and the log are the application layer's
(``cheetah3_gym.app``), and the layer contract lets only ``app`` import upwards, never
``envs`` import ``app``. The wrapper only reads: an episode's observations, rewards and
metrics are the same with and without it.
"""

from __future__ import annotations

import json

import gymnasium as gym

from cheetah3_gym.app import bus


def task_header(env: gym.Env, seed: int | None, every: int) -> bytes:
    """The header event of an env episode's log: the format of ``cheetah3 run --log``'s
    logs, ``spec`` null (no ``RunSpec``: ``cheetah3 replay`` cannot re-run a policy it does
    not have) and ``task``: the env id and keywords, controller, gait and reset seed."""
    from cheetah3_gym.files import jsonable

    base = env.unwrapped
    spec = env.spec
    return json.dumps(
        {
            "format": bus.FORMAT,
            "spec": None,
            "task": {
                "id": None if spec is None else spec.id,
                "kwargs": jsonable({} if spec is None else dict(spec.kwargs)),
                "controller": base.controller_name,
                "gait": base.gait_name,
                "seed": seed,
            },
            "seed": seed,
            "every": every,
            "channels": {name: cls.__name__ for name, cls in bus.CHANNELS.items()},
            "versions": bus.versions(),
        },
        sort_keys=True,
    ).encode("utf-8")


class _Publisher:
    """Publishes every event on its channel at ``url`` (``bus.check_url``: multicast only
    with ``ttl=0``); listens for nothing (a policy, not the bus, drives an env)."""

    def __init__(self, url: str, lc=None):
        import lcm

        self.url = bus.check_url(url)
        if lc is None:
            try:
                lc = lcm.LCM(self.url)
            except RuntimeError:
                raise ValueError(f"{url!r}: LCM could not open this URL") from None
        self.lc = lc

    def __call__(self, utime: int, channel: str, data: bytes) -> None:
        self.lc.publish(channel, data)


class LcmRecord(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Writes each episode's channels (every locomotion tick, 1 kHz, or every ``every``
    ticks; the MPC plan at each solve) as an LCM event log at ``path`` and/or publishes
    them on ``url``. A ``path`` with ``{episode}`` is formatted with the episode's index
    (0, 1, ...); without it, each reset rewrites the file (it holds the latest episode).
    The log is closed when the episode ends (terminated or truncated), at the next reset
    or at :meth:`close`. ``ValueError`` for neither a path nor a URL, a bad ``every`` or a
    bad URL; the folder of ``path`` must exist. ``lc``: an ``lcm.LCM`` already open on
    ``url`` (``memq://`` is one process's, one instance's)."""

    def __init__(
        self, env: gym.Env, path: str | None = None, url: str | None = None, every: int = 1, lc=None
    ):
        gym.utils.RecordConstructorArgs.__init__(self, path=path, url=url, every=every)
        gym.Wrapper.__init__(self, env)
        if path is None and url is None:
            raise ValueError("LcmRecord: path = None and url = None: expected a log path, an LCM URL or both")
        if path is not None and not isinstance(path, str):
            raise ValueError(f"path = {path!r}: expected a file name (str) or None")
        if not isinstance(every, int) or isinstance(every, bool) or every < 1:
            raise ValueError(f"every = {every!r}: expected a positive int (1: every tick)")
        if not hasattr(env.unwrapped, "controller") or not hasattr(env.unwrapped, "sim"):
            raise ValueError(f"{env.unwrapped!r}: expected a cheetah3 task env (envs.base)")
        self.path, self.every = path, every
        self.publisher = None if url is None else _Publisher(url, lc)
        self.episode = -1
        self.writer: bus.LogWriter | None = None
        self.log_path: str | None = None
        """The file of the current (or last) episode's log."""

    def _close_log(self) -> None:
        if self.writer is not None:
            self.writer.close()
            self.writer = None

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        from cheetah3_gym.app.runner import tap_stack

        self._close_log()
        obs, info = self.env.reset(seed=seed, options=options)
        self.episode += 1
        sinks = []
        if self.path is not None:
            self.log_path = self.path.format(episode=self.episode) if "{episode}" in self.path else self.path
            try:
                self.writer = bus.LogWriter(self.log_path)
            except OSError as exc:
                raise ValueError(f"path = {self.log_path!r}: cannot write the log ({exc.strerror})") from None
            sinks.append(self.writer)
        if self.publisher is not None:
            sinks.append(self.publisher)
        for sink in sinks:
            sink(0, bus.HEADER_CHANNEL, task_header(self.env, seed, self.every))
        base = self.env.unwrapped
        # Each reset builds a fresh controller: tap the new one. The command and gait the
        # controller follows at the tick (the env sets them before the stack's step).
        tap_stack(
            base,
            bus.ChannelRecorder(
                base,
                sink=self.publisher,
                every=self.every,
                log=self.writer,
                command=lambda: base._cmd,
                gait=lambda t: base._gait_command(t) or "stand",
            ),
        )
        return obs, info

    def step(self, action):
        obs, reward, terminated, truncated, info = self.env.step(action)
        if terminated or truncated:
            self._close_log()
        return obs, reward, terminated, truncated, info

    def close(self) -> None:
        self._close_log()
        super().close()
