"""A policy's episode on the bus (``cheetah3_gym.app.record.LcmRecord``) and the replay's
video and playback (``cheetah3 replay --video``, ``--speed``)."""

import json

import gymnasium as gym
import lcm
import numpy as np
import pytest

import cheetah3_gym.registration  # noqa: F401 (the ids)
from cheetah3_gym.app import bus
from cheetah3_gym.app.cli import main
from cheetah3_gym.app.record import LcmRecord

STEPS = 35  # 0.7 s at 50 Hz: the stand (0.5 s), then the gait


def _episode(env, seed=2):
    obs, _ = env.reset(seed=seed)
    rewards, done = [], False
    action = np.zeros(env.action_space.shape, dtype=env.action_space.dtype)  # a zero residual
    while not done:
        obs, reward, terminated, truncated, info = env.step(action)
        rewards.append(reward)
        done = terminated or truncated
    return obs, rewards, info["metrics"]


@pytest.fixture(scope="module")
def stairs_log(tmp_path_factory):
    folder = tmp_path_factory.mktemp("record")
    plain = _episode(gym.make("Cheetah3/Stairs-v0", max_episode_steps=STEPS))
    make = gym.make("Cheetah3/Stairs-v0", max_episode_steps=STEPS)
    env = LcmRecord(make, str(folder / "ep{episode}.lcmlog"))
    recorded = _episode(env)
    assert env.writer is None  # closed at the episode's end
    return env, plain, recorded, str(folder / "ep0.lcmlog")


def test_an_env_episode_is_logged_without_changing_it_and_plots(stairs_log, tmp_path, capsys):
    env, plain, recorded, path = stairs_log
    assert np.array_equal(plain[0], recorded[0]) and plain[1] == recorded[1]

    def same(d):  # NaN (nothing to measure yet) compares equal as JSON text
        return json.dumps({k: v for k, v in d.items() if k != "realtime_factor"}, sort_keys=True, default=str)

    assert same(plain[2]) == same(recorded[2])
    events = list(lcm.EventLog(path))
    head = json.loads(events[0].data)
    assert head["format"] == bus.FORMAT and head["spec"] is None
    assert head["task"]["id"] == "Cheetah3/Stairs-v0" and head["task"]["seed"] == 2
    ticks = [e for e in events if e.channel == "gait_state"]
    assert len(ticks) == STEPS * 20  # every 1 kHz tick of the episode
    gaits = {bus.T.gait_state_lcmt.decode(e.data).gait for e in ticks}
    assert gaits == {"stand", "trot"}
    out = tmp_path / "plots"
    assert main(["plot", path, "--out", str(out)]) == 0
    assert len(list(out.glob("*.png"))) == 7
    assert main(["replay", path]) == 2
    assert "a log of an env episode (Cheetah3/Stairs-v0)" in capsys.readouterr().err


def test_each_episode_gets_its_file_and_the_bus_gets_the_channels(tmp_path):
    lc = lcm.LCM("memq://")
    got = []
    lc.subscribe("ground_truth", lambda channel, data: got.append(data))
    env = LcmRecord(
        gym.make("Cheetah3/Treadmill-v0", max_episode_steps=2),
        str(tmp_path / "t{episode}.lcmlog"),
        url="memq://",
        lc=lc,
        every=10,
    )
    _episode(env, seed=0)
    _episode(env, seed=1)
    env.close()
    while lc.handle_timeout(0) > 0:
        pass
    assert len(got) == 2 * 2 * 20 // 10
    assert sorted(p.name for p in tmp_path.iterdir()) == ["t0.lcmlog", "t1.lcmlog"]
    assert json.loads(next(iter(lcm.EventLog(str(tmp_path / "t1.lcmlog")))).data)["seed"] == 1


def test_bad_record_arguments_are_refused():
    env = gym.make("Cheetah3/Flat-v0")
    with pytest.raises(ValueError, match="expected a log path, an LCM URL or both"):
        LcmRecord(env)
    with pytest.raises(ValueError, match="every = 0: expected a positive int"):
        LcmRecord(env, "x.lcmlog", every=0)
    with pytest.raises(ValueError, match="expected ttl=0"):
        LcmRecord(env, url="udpm://239.255.76.67:7667?ttl=1")


def test_replay_video_draws_the_logged_truth(tmp_path, capsys):
    import imageio.v2 as imageio

    from cheetah3_gym.app.runner import RunSpec, run_flat

    spec = RunSpec(duration=0.5, seed=1)
    path = str(tmp_path / "flat.lcmlog")
    writer = bus.LogWriter(path)
    run_flat(spec, hooks=bus.BusHooks(spec, sinks=[writer], every=5))
    writer.close()
    out = tmp_path / "flat.mp4"
    assert main(["replay", path, "--video", str(out)]) == 0
    assert "25 frames written" in capsys.readouterr().out  # 0.5 s at 50 fps
    frames = imageio.mimread(str(out))
    assert len(frames) == 25 and frames[0].std() > 5.0  # a picture, not a blank buffer


def test_replay_speed_plays_the_log_onto_the_bus(stairs_log, capsys):
    import time

    from cheetah3_gym.app.playback import play

    path = stairs_log[3]
    lc = lcm.LCM("memq://")
    got = []
    lc.subscribe(".*", lambda channel, data: got.append(channel))
    t0 = time.perf_counter()
    n = play(path, speed=20.0, url="memq://", lc=lc)
    assert time.perf_counter() - t0 >= 0.69 / 20  # paced: 0.7 s of log at 20x
    while lc.handle_timeout(0) > 0:
        pass
    events = list(lcm.EventLog(path))
    assert n == len(events) and got == [e.channel for e in events]
    with pytest.raises(SystemExit, match="2"):
        main(["replay", path, "--speed", "0"])
    assert "'0': expected a positive number" in capsys.readouterr().err
    for argv, message in (
        (["replay", path, "--lcm", "memq://"], "--lcm without --speed"),
        (["replay", path, "--speed", "2", "--lcm", "udpm://239.255.76.67:7667?ttl=3"], "expected ttl=0"),
        (["replay", path, "--video", "/no/such/folder/x.mp4"], "expected a file name in an existing folder"),
    ):
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (argv, err)
