"""The robot's bus (``cheetah3_gym.app``): LCM types, logs, replay, plots and the live bus."""

import json
import os
import shutil
import subprocess

import lcm
import numpy as np
import pytest

from cheetah3_gym.app import bus
from cheetah3_gym.app.cli import main
from cheetah3_gym.app.replay import LogError, read_header, replay
from cheetah3_gym.app.runner import RunSpec, run_flat

SPEC = RunSpec(duration=1.5, seed=3)
TYPES_DIR = os.path.join(os.path.dirname(bus.__file__), "cheetah3_lcm")
#: Metrics that time the wall clock: the only ones a log may change.
WALL_CLOCK = ("realtime_factor", "mpc_solve_ms_median", "mpc_solve_ms_p99", "qp_solve_ms_median")


def _values(cls, rng):
    msg, values = cls(), []
    for name, typename, dims in zip(cls.__slots__, cls.__typenames__, cls.__dimensions__, strict=True):
        n = dims[0] if dims else None
        if typename == "string":
            v = "trot"
        elif typename == "boolean":
            v = [bool(x) for x in rng.random(n) > 0.5] if n else True
        elif typename.startswith("int"):
            v = [int(x) for x in rng.integers(-9, 9, n)] if n else -7
        else:
            v = [float(x) for x in rng.normal(size=n)] if n else 1.25
        setattr(msg, name, v)
        values.append(np.array(v) if isinstance(v, list) else v)
    return msg, values


@pytest.mark.parametrize("channel", sorted(bus.CHANNELS))
def test_types_round_trip_and_the_packer_writes_the_generated_bytes(channel):
    cls = bus.CHANNELS[channel]
    msg, values = _values(cls, np.random.default_rng(len(channel)))
    data = bus.PACKERS[channel].pack(*values)
    assert data == msg.encode()
    back = cls.decode(data)
    assert back.encode() == data
    assert data[:8] == cls._get_packed_fingerprint()
    with pytest.raises(ValueError, match="Decode error"):
        cls.decode(b"\0" * 8 + data[8:])


@pytest.mark.skipif(shutil.which("lcm-gen") is None, reason="lcm-gen is not installed")
def test_the_committed_python_is_what_lcm_gen_makes_of_the_definitions(tmp_path):
    defs = sorted(os.path.join(TYPES_DIR, f) for f in os.listdir(TYPES_DIR) if f.endswith(".lcm"))
    assert len(defs) == len(bus.CHANNELS)
    subprocess.run(["lcm-gen", "-p", "--ppath", str(tmp_path), *defs], check=True)
    for name in os.listdir(tmp_path / "cheetah3_lcm"):
        with open(tmp_path / "cheetah3_lcm" / name) as a, open(os.path.join(TYPES_DIR, name)) as b:
            assert a.read() == b.read(), name


@pytest.mark.skipif(shutil.which("lcm-gen") is None, reason="lcm-gen is not installed")
def test_cheetah_software_definitions_have_our_fingerprints(tmp_path):
    # Cheetah-Software's lcm-types (no package): the hash covers member names, types and
    # sizes, so its tools decode our messages.
    theirs = {
        "state_estimator_lcmt": "float p[3]; float vWorld[3]; float vBody[3]; float rpy[3]; "
        "float omegaBody[3]; float omegaWorld[3]; float quat[4];",
        "leg_control_data_lcmt": "float q[12]; float qd[12]; float p[12]; float v[12]; float tau_est[12];",
        "leg_control_command_lcmt": "float tau_ff[12]; float f_ff[12]; float q_des[12]; float qd_des[12]; "
        "float p_des[12]; float v_des[12]; float kp_cartesian[12]; float kd_cartesian[12]; "
        "float kp_joint[12]; float kd_joint[12];",
    }
    for name, body in theirs.items():
        (tmp_path / f"{name}.lcm").write_text(f"struct {name} {{ {body} }}\n")
        subprocess.run(["lcm-gen", "-p", "--ppath", str(tmp_path), str(tmp_path / f"{name}.lcm")], check=True)
        text = (tmp_path / f"{name}.py").read_text()
        ours = getattr(bus.T, name)._get_hash_recursive([])
        assert _hash(text) == ours, name


def _hash(generated: str) -> int:
    namespace: dict = {}
    exec(compile(generated, "<lcm-gen>", "exec"), namespace)
    cls = next(v for k, v in namespace.items() if k.endswith("_lcmt"))
    return cls._get_hash_recursive([])


@pytest.fixture(scope="module")
def logged(tmp_path_factory):
    path = str(tmp_path_factory.mktemp("bus") / "run.lcmlog")
    plain = run_flat(SPEC).as_dict()
    writer = bus.LogWriter(path)
    metrics = run_flat(SPEC, hooks=bus.BusHooks(SPEC, sinks=[writer])).as_dict()
    writer.close()
    return path, plain, metrics


def test_a_log_holds_every_channel_at_its_rate_and_changes_no_metric(logged):
    path, plain, metrics = logged

    def same(d):  # NaN (nothing to measure) compares equal as JSON text
        return json.dumps({k: v for k, v in d.items() if k not in WALL_CLOCK}, sort_keys=True, default=str)

    assert same(metrics) == same(plain)
    events = list(lcm.EventLog(path))
    assert events[0].channel == bus.HEADER_CHANNEL
    head = json.loads(events[0].data)
    assert head["format"] == bus.FORMAT and head["spec"]["seed"] == 3 and head["versions"]["lcm"]
    counts = {}
    for e in events[1:]:
        counts[e.channel] = counts.get(e.channel, 0) + 1
    for channel in ("leg_control_data", "leg_control_command", "state_estimator", "ground_truth"):
        assert counts[channel] == 1500, channel
    assert 40 <= counts["mpc_plan"] <= 50  # the MPC's 30 Hz
    for channel, cls in bus.CHANNELS.items():  # the compiled encoder writes what lcm-gen's classes do
        data = next((e.data for e in events if e.channel == channel), None)
        assert data is None and channel == bus.COMMAND_CHANNEL or cls.decode(data).encode() == data, channel
    truth = bus.T.ground_truth_lcmt.decode(next(e.data for e in events if e.channel == "ground_truth"))
    assert truth.p[2] == pytest.approx(0.45, abs=0.05)


def test_a_log_replays_bit_identical(logged):
    result = replay(logged[0])
    assert result.identical and not result.truncated
    assert result.events > 9000


def test_replay_says_where_a_tampered_log_parts(logged, tmp_path):
    path = str(tmp_path / "tampered.lcmlog")
    out = lcm.EventLog(path, "w", overwrite=True)
    for e in lcm.EventLog(logged[0]):
        data = e.data
        if e.channel == "ground_truth" and e.timestamp == 400_000:
            msg = bus.T.ground_truth_lcmt.decode(data)
            msg.qd = (msg.qd[0] + 1e-9, *msg.qd[1:])
            data = msg.encode()
        out.write_event(e.timestamp, e.channel, data)
    out.close()
    result = replay(path)
    assert not result.identical
    assert (result.time_s, result.channel, result.field) == (0.4, "ground_truth", "qd")


def test_a_truncated_log_reads_and_replays_up_to_its_end(logged, tmp_path):
    path = str(tmp_path / "cut.lcmlog")
    with open(logged[0], "rb") as f:
        data = f.read()
    with open(path, "wb") as f:
        f.write(data[: len(data) // 3 + 17])  # mid-event
    assert len(list(lcm.EventLog(path))) > 1000
    result = replay(path)
    assert result.identical and result.truncated and 0.3 < result.time_s < 0.7


def test_plot_writes_every_figure(logged, tmp_path, capsys):
    from cheetah3_gym.app.plot import FIGURES

    out = tmp_path / "plots"
    assert main(["plot", logged[0], "--out", str(out)]) == 0
    for name, _ in FIGURES:
        assert (out / name).stat().st_size > 10_000, name
    html = (out / "index.html").read_text()
    assert all(name in html for name, _ in FIGURES)


def _log_with_header(path, head):
    log = lcm.EventLog(str(path), "w", overwrite=True)
    log.write_event(0, bus.HEADER_CHANNEL, json.dumps(head).encode())
    log.close()
    return str(path)


def test_bad_logs_and_bus_options_are_refused_in_one_line(logged, tmp_path, capsys):
    head = json.loads(next(iter(lcm.EventLog(logged[0]))).data)
    not_lcm = tmp_path / "x.lcmlog"
    not_lcm.write_bytes(b"not a log at all" * 10)
    headerless = tmp_path / "y.lcmlog"
    log = lcm.EventLog(str(headerless), "w", overwrite=True)
    log.write_event(0, "leg_control_data", b"\0" * 16)
    log.close()
    cases = [
        (["replay", str(tmp_path / "missing.lcmlog")], "no such file"),
        (["replay", str(not_lcm)], "not a cheetah3 log"),
        (["replay", str(headerless)], "not a cheetah3 log"),
        (["replay", _log_with_header(tmp_path / "f.lcmlog", {**head, "format": "o/9"})], "log format 'o/9'"),
        (
            [
                "replay",
                _log_with_header(tmp_path / "v.lcmlog", {**head, "versions": {"cheetah3-gym": "0.0.1"}}),
            ],
            "written by cheetah3-gym 0.0.1",
        ),
        (["plot", str(not_lcm)], "not a cheetah3 log"),
        (["run", "--duration", "1", "--lcm", "bogus://x"], "expected an LCM URL"),
        (["run", "--duration", "1", "--lcm", "udpm://239.255.76.67:7667?ttl=1"], "expected ttl=0"),
        (["run", "--duration", "1", "--log", str(tmp_path / "no" / "r.lcmlog")], "does not exist"),
        (["run", "--task", "stairs", "--log", str(tmp_path / "r.lcmlog")], "applies to --task flat only"),
        (["run", "--log-every", "2"], "--log-every without --log"),
    ]
    for argv, message in cases:
        assert main(argv) == 2, argv
        err = capsys.readouterr().err
        assert message in err and err.count("\n") == 1, (argv, err)


def test_a_command_on_the_bus_drives_the_run_and_replays(tmp_path):
    lc = lcm.LCM("memq://")
    live = bus.LiveBus("memq://", lc=lc)
    truth = []
    path = str(tmp_path / "driven.lcmlog")
    writer = bus.LogWriter(path)

    def keep(utime, channel, data):
        if channel == "ground_truth":
            truth.append(bus.T.ground_truth_lcmt.decode(data).vWorld[0])

    spec = RunSpec(duration=2.0, seed=1, speed=1.0)
    lc.publish(bus.COMMAND_CHANNEL, bus.command_message(vx=-0.8).encode())
    lc.publish(bus.COMMAND_CHANNEL, b"garbage")  # dropped with a line on stderr
    run_flat(spec, hooks=bus.BusHooks(spec, sinks=[live, writer, keep], bus=live))
    writer.close()
    assert np.mean(truth[-300:]) < -0.3  # commanded 1 m/s forward; the bus said 0.8 back
    commands = [e for e in lcm.EventLog(path) if e.channel == bus.COMMAND_CHANNEL]
    assert len(commands) == 1 and commands[0].timestamp == 0
    assert replay(path).identical
    assert read_header(path)["spec"]["speed"] == 1.0


def test_a_bad_command_is_refused_not_clipped():
    from cheetah3_gym.controllers.command import CommandConfig

    with pytest.raises(ValueError, match=r"vx = 5.0: expected a value in \[-1, 3\]"):
        bus.check_command(bus.command_message(vx=5.0), CommandConfig())
    with pytest.raises(ValueError, match="gait = 'hop'"):
        bus.check_command(bus.command_message(gait="hop"), CommandConfig())
    assert bus.check_url("udpm://239.255.76.67:7667") == "udpm://239.255.76.67:7667?ttl=0"
    with pytest.raises(LogError):
        read_header("/nonexistent.lcmlog")
