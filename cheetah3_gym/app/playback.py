"""A log played back without re-simulating it: a video of its ground truth
(``cheetah3 replay FILE --video out.mp4``) and its events onto the live bus at a chosen
pace (``cheetah3 replay FILE --speed X [--lcm URL]``), for a log of ``cheetah3 run --log``
or of an env episode (``cheetah3_gym.app.record.LcmRecord``).
"""

from __future__ import annotations

import math
import time

from cheetah3_gym.app import DEFAULT_URL, bus
from cheetah3_gym.app.replay import LogError, read_events, read_header


def _render_env(head: dict, path: str):
    """The env the log's run had (the flat run's spec, or the task's id and keywords), reset
    with its seed, rendering ``rgb_array`` frames from its tracking camera."""
    task = head.get("task")
    if head.get("spec") is None and isinstance(task, dict):
        import gymnasium as gym

        import cheetah3_gym.registration  # noqa: F401 (the ids)

        try:
            env = gym.make(task["id"], render_mode="rgb_array", **(task.get("kwargs") or {}))
        except (gym.error.Error, TypeError, ValueError, KeyError) as exc:
            raise LogError(f"{path!r}: its task {task.get('id')!r} does not make an env ({exc})") from None
    else:
        from cheetah3_gym.app.runner import make_env

        try:
            spec = bus.spec_from_json(head.get("spec"))
        except (TypeError, ValueError) as exc:
            raise LogError(f"{path!r}: its header's run spec does not load ({exc})") from None
        env = make_env(spec, render_mode="rgb_array")
    seed = head.get("seed")
    env.reset(seed=seed if isinstance(seed, int) else 0)
    return env


def video(path: str, out: str, fps: float | None = None) -> int:
    """Write an mp4 of the log's ground truth (``ground_truth`` events: trunk pose and joint
    angles set into the model's ``qpos``, drawn by the env's renderer, tracking camera) at
    ``fps`` frames per simulated second (default: the env's ``render_fps``, 50); the number
    of frames. Velocities and the world's moving parts (a belt, a rope) are not in the log:
    the robot is drawn where it was, its surroundings as at the reset."""
    import imageio.v2 as imageio

    head = read_header(path)
    truth = [e for e in read_events(path) if e.channel == "ground_truth"]
    if not truth:
        raise LogError(f"{path!r}: the log has no ground_truth events (expected a run of at least one tick)")
    env = _render_env(head, path)
    try:
        base = env.unwrapped
        qpos = base.data.qpos
        fps = float(fps or env.metadata["render_fps"])
        period_us = 1e6 / fps
        writer = imageio.get_writer(out, fps=fps, codec="libx264", quality=7, macro_block_size=8)
        t0, k = truth[0].timestamp, 0
        frames = int((truth[-1].timestamp - t0) / period_us + 1e-9) + 1
        try:
            for i in range(frames):
                t = t0 + i * period_us
                while k + 1 < len(truth) and truth[k + 1].timestamp <= t + 0.5:  # the last truth by t
                    k += 1
                msg = bus.T.ground_truth_lcmt.decode(truth[k].data)
                qpos[0:3], qpos[3:7], qpos[7:19] = msg.p, msg.quat, msg.q
                writer.append_data(env.render())
        finally:
            writer.close()
    finally:
        env.close()
    return frames


def play(path: str, speed: float = 1.0, url: str = DEFAULT_URL, lc=None) -> int:
    """Publish every event of the log (the header included) on its channel at ``url``, at
    ``speed`` times the simulation's pace (the events' times), as ``lcm-logplayer`` does;
    the number of events published. ``lc``: an ``lcm.LCM`` already open on ``url``
    (``memq://`` is one instance's). ``ValueError`` for a bad speed or URL."""
    import lcm

    if not (isinstance(speed, (int, float)) and math.isfinite(speed) and speed > 0):
        raise ValueError(f"speed = {speed!r}: expected a positive number (1: real time)")
    read_header(path)
    url = bus.check_url(url)
    if lc is None:
        try:
            lc = lcm.LCM(url)
        except RuntimeError:
            raise ValueError(f"{url!r}: LCM could not open this URL") from None
    log = bus_events(path)
    wall0 = time.perf_counter()
    n = 0
    t0 = None
    for e in log:
        t0 = e.timestamp if t0 is None else t0
        ahead = (e.timestamp - t0) / 1e6 / speed - (time.perf_counter() - wall0)
        if ahead > 0:
            time.sleep(ahead)
        lc.publish(e.channel, e.data)
        n += 1
    return n


def bus_events(path: str):
    """Every event of a log, its header first."""
    from cheetah3_gym.app.replay import open_log

    log = open_log(path)
    try:
        yield from log
    finally:
        log.close()
