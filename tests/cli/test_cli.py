"""The ``cheetah3`` command: malformed invocations exit with code 2 and one line of error
(no traceback); every option acts where it is accepted or is refused; JSON is strict;
the help lists the gaits and the task options."""

import json
import os
import subprocess
import sys

import pytest

from cheetah3_gym.app import cli, cli_run


def _main(argv, capsys):
    """(exit code, stdout, stderr lines) of ``cheetah3 ARGV`` in this process; an exception
    escaping ``main`` (a traceback) fails the test."""
    try:
        code = cli.main(argv)
    except SystemExit as exc:
        code = exc.code
    out, err = capsys.readouterr()
    return code, out, [ln for ln in err.splitlines() if ln.strip()]


MALFORMED = [
    (["run", "--task", "treadmill", "--speeds", "1,,2"], r"--speeds: '1,,2': empty element"),
    (["run", "--task", "rope-pull", "--strength", "a,b"], r"--strength: 'a,b': expected 2 comma-separated"),
    (
        ["run", "--task", "stairs", "--set", "params=abc"],
        r"params = 'abc': expected a cheetah3_gym.plant.params",
    ),
    (["run", "--task", "stairs", "--set", "rize=0.1"], r"unknown keyword\(s\) \['rize'\] for StairsEnv"),
    (["run", "--task", "stairs", "--set", "rise"], r"--set: 'rise': expected KEY=VALUE"),
    (["run", "--task", "stairs", "--video", "/no/such/dir/a.mp4"], r"folder '/no/such/dir' does not exist"),
    (["run", "--task", "stairs", "--video", "."], r"--video '.': is a folder"),
    (["run", "--video", "out.gif"], r"--video 'out.gif': expected a file name ending in .mp4"),
    # Options that do not apply where they are given.
    (["run", "--task", "stairs", "--no-noise", "--push", "80"], r"--push applies to --task flat only"),
    (["run", "--task", "stairs", "--lateral", "0.2"], r"--lateral applies to --task flat only"),
    (["run", "--task", "stairs", "--yaw-rate", "0.2"], r"--yaw-rate applies to --task flat only"),
    (["run", "--task", "stairs", "--push-time", "3"], r"--push-time applies to --task flat only"),
    (["run", "--task", "stairs", "--mpc-solver", "osqp"], r"--mpc-solver applies to --task flat only"),
    (["run", "--task", "stairs", "--gait-switch", "3:bound"], r"--gait-switch applies to --task flat only"),
    (["run", "--task", "treadmill", "--speed", "1"], r"--speed does not apply to --task treadmill"),
    (["run", "--task", "treadmill", "--rise", "0.1"], r"unknown keyword\(s\) \['rise'\] for TreadmillEnv"),
    (["run", "--task", "stairs", "--rise", "0.15", "--set", "rise=0.1"], r"rise is given twice"),
    (
        ["run", "--task", "stairs", "--no-noise", "--set", "sensor_noise=true"],
        r"sensor_noise is given twice \(also as --no-noise\)",
    ),
    (["run", "--task", "stairs", "--set", "seed=3"], r"--set seed=...: use --seed"),
    (["run", "--task", "stairs", "--set", "render_mode=human"], r"--set render_mode=...: use --video"),
    (["run", "--rise", "0.15"], r"--rise is a task option: it does not apply to --task flat"),
    (["run", "--set", "foo=1"], r"--set foo=...: --set does not apply to --task flat"),
    (["run", "--episodes", "3"], r"--episodes 3: the flat run is one episode"),
    (["run", "--episodes", "0"], r"--episodes: '0': expected a positive integer"),
    (["run", "--task", "stairs", "--episodes", "-2"], r"--episodes: '-2': expected a positive integer"),
    (["run", "--seed", "-1"], r"--seed: '-1': expected a non-negative integer"),
    (["run", "--duration", "0"], r"--duration: '0': expected a positive number"),
    (["run", "--speed", "nan"], r"--speed: 'nan': expected a number \(finite\)"),
    # Commands beyond the controller's limits.
    (["run", "--speed", "100"], r"--speed 100: expected a value in \[-1, 3\] m/s"),
    (["run", "--lateral", "2"], r"--lateral 2: expected a value in \[-1, 1\] m/s"),
    (["run", "--yaw-rate", "-4"], r"--yaw-rate -4: expected a value in \[-3.142, 3.142\] rad/s"),
    (["run", "--push", "1e9"], r"--push 1e\+09: expected at most 1000 N"),
    (
        ["run", "--push", "50", "--push-time", "50", "--duration", "5"],
        r"--push-time 50: the 0.2 s push must end within the run",
    ),
    (["run", "--push-time", "2"], r"--push-time without --push"),
    (
        ["run", "--gait-switch", "20:bound", "--duration", "5"],
        r"--gait-switch 20:bound: expected a time within the run",
    ),
    (["run", "--gait-switch", "3:galop"], r"gait 'galop': expected one of"),
    (["run", "--pose", "0.1,0,0"], r"--pose needs --gait stand \(got --gait trot\)"),
    (["run", "--gait", "stand", "--pose", "0.8,0,0"], r"--pose 0.8,0,0: roll = 0.8: expected within ±0.5"),
    (["run", "--gait", "stand", "--pose", "0.1,0"], r"expected 3 comma-separated numbers, got 2"),
    (["run", "--gait", "stand", "--pose", "0.1,0,0", "--speed", "0.5"], r"expected --speed 0"),
    (["run", "--gait", "stand", "--pose", "0.1,0,0", "--duration", "2"], r"commanded at 2.5 s"),
    (["run", "--gait", "stand", "--lift-leg", "XX"], r"--lift-leg: invalid choice: 'XX'"),
    (
        ["run", "--gait", "stand", "--lift-leg", "FR", "--duration", "5"],
        r"--duration 5: --lift-leg FR runs from 2.5 s to 10.2 s; expected --duration 11 or more",
    ),
    (["run", "--gait", "stand", "--lift-leg", "FR", "--pose", "0,0,0"], r"--pose and --lift-leg together"),
    (["run", "--task", "stairs", "--lift-leg", "FR"], r"--lift-leg applies to --task flat only"),
    (
        ["run", "--stance-height", "0.7"],
        r"--stance-height 0.7: expected a trunk height within \[0.25, 0.6\] m",
    ),
    (["run", "--gait", "galop"], r"--gait: invalid choice: 'galop'"),
    (["run", "--task", "ice"], r"--task: invalid choice: 'ice'"),
    (["fly"], r"invalid choice: 'fly'"),
    (["run", "--bogus"], r"unrecognized arguments: --bogus"),
]


@pytest.mark.parametrize("argv, message", MALFORMED, ids=[" ".join(a) for a, _ in MALFORMED])
def test_malformed_invocations_exit_2_with_one_line(argv, message, capsys):
    import re

    code, out, err = _main(argv, capsys)
    assert code == 2
    assert len(err) == 1, err
    assert err[0].startswith("cheetah3")
    assert re.search(message, err[0]), err[0]
    assert "Traceback" not in out


def _process(argv, **env):
    environ = {k: v for k, v in os.environ.items() if k not in ("DISPLAY", "WAYLAND_DISPLAY")}
    environ.update(env)
    return subprocess.run(
        [sys.executable, "-m", "cheetah3_gym.app.cli", *argv],
        capture_output=True,
        text=True,
        timeout=300,
        env=environ,
    )


@pytest.mark.parametrize(
    "argv, env, message",
    [
        # Slow: the same refusal in this process is MALFORMED's, and a real process's exit
        # and one line are the "env" case's (refused later, at the environment's construction).
        pytest.param(
            ["run", "--task", "treadmill", "--speeds", "1,,2"], {}, "empty element", marks=pytest.mark.slow
        ),
        (["run", "--task", "stairs", "--set", "params=abc"], {}, "params = 'abc'"),
        (
            ["run", "--task", "stairs", "--duration", "0.1", "--video", "x.mp4"],
            {"MUJOCO_GL": "glfw"},
            "MUJOCO_GL=glfw renders through a window and needs a display",
        ),
        (
            ["run", "--task", "stairs", "--duration", "0.1"],
            {"MUJOCO_GL": "bogus"},
            "import mujoco failed with MUJOCO_GL='bogus'",
        ),
    ],
    ids=["parse", "env", "glfw-without-display", "bad-backend"],
)
def test_malformed_invocations_in_a_process(argv, env, message, tmp_path):
    p = _process(argv, **env)
    assert p.returncode == 2, p.stderr
    lines = [ln for ln in p.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and message in lines[0], p.stderr
    assert "Traceback" not in p.stderr and not (tmp_path / "x.mp4").exists()


def _strict_json(text):
    def refuse(constant):
        raise AssertionError(f"not JSON: {constant}")

    return json.loads(text, parse_constant=refuse)


def test_task_options_reach_the_environment(capsys):
    code, out, err = _main(
        [
            "run",
            "--task",
            "stairs",
            "--duration",
            "0.1",
            "--episodes",
            "2",
            "--no-noise",
            "--no-contact-detection",
            "--rise",
            "0.15",
            "--set",
            "operator_gain=0.2",
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    result = _strict_json(out)
    s = result["settings"]
    assert s["sensor_noise"] is False and s["contact_detection"] is False
    assert s["rise"] == 0.15 and s["operator_gain"] == 0.2 and s["steps"] == 4  # given and defaults
    assert result["max_episode_steps"] == 5 and [e["seed"] for e in result["episodes"]] == [0, 1]
    assert result["fell_rate"] == 0.0 and "fell" not in result and result["env_steps"] == 5.0
    # --set takes booleans and ranges.
    code, out, err = _main(
        [
            "run",
            "--task",
            "rope-pull",
            "--duration",
            "0.06",
            "--set",
            "sensor_noise=false",
            "--set",
            "strength=10,20",
            "--set",
            "terrain=stairs",
            "--json",
        ],
        capsys,
    )
    assert code == 0, err
    s = _strict_json(out)["settings"]
    assert s["sensor_noise"] is False and s["strength"] == [10.0, 20.0] and s["terrain"] == "stairs"


def test_flat_run_json_is_strict_and_says_what_was_commanded(capsys):
    code, out, err = _main(["run", "--duration", "0.3", "--speed", "0.5", "--no-noise", "--json"], capsys)
    assert code == 0, err
    result = _strict_json(out)  # metrics without samples (the run is shorter than 3 s) are null
    assert result["velocity_rmse_mps"] is None
    assert result["commanded_speed_mps"] == 0.5 and result["settings"]["sensor_noise"] is False
    assert result["task"] == "flat" and not result["fell"]


def test_flat_run_says_what_ran_and_a_warm_second_run_compiles_nothing(capsys):
    """The output names the run (duration, controller, estimator, noise, wall time) and
    explains the mean speed and ``n/a``; the compile notice comes only when kernels of this
    run are not cached (the QP run never compiles the MPC's solver)."""
    argv = ["run", "--duration", "0.3", "--controller", "qp"]
    code, _, err = _main(argv, capsys)  # compiles what is not cached yet
    assert code == 0, err
    code, out, err = _main(argv, capsys)
    assert code == 0 and not any("compiling" in line for line in err), err
    assert "task=flat 0.3 s controller=qp estimator=kalman noise=on gait=trot" in out
    assert "the 1 s stand and 1 s ramp included" in out and "s of wall time in all" in out
    assert "velocity_rmse_mps      n/a" in out
    assert "n/a: nothing to measure: tracking errors and perception count from 3 s" in out


def test_lift_leg_runs_long_enough_for_the_manoeuvre(capsys, monkeypatch):
    """``--lift-leg`` without ``--duration``: the run spans the whole manoeuvre (from 2.5 s,
    plus a second), standing still; the run itself is stubbed (the manoeuvre is
    ``tests/controllers/test_limb.py``'s)."""
    from cheetah3_gym.app import runner
    from cheetah3_gym.plant.metrics import EpisodeMetrics

    specs = []

    def fake_run_flat(spec, hooks=None):
        specs.append(spec)
        return EpisodeMetrics(duration_s=spec.duration)

    monkeypatch.setattr(runner, "run_flat", fake_run_flat)
    code, out, err = _main(["run", "--gait", "stand", "--lift-leg", "HL", "--json"], capsys)
    assert code == 0, err
    (spec,) = specs
    assert spec.lift_leg == "HL" and spec.duration == 12 and spec.speed == 0.0 and spec.manoeuvre_time == 2.5
    assert _strict_json(out)["settings"]["lift_leg"] == "HL"


@pytest.mark.slow
def test_flat_run_lifts_a_leg_above_the_body(capsys):
    """Fig. 6c from the command line: the run is long enough for the whole manoeuvre, the
    robot stays up and the settings say what was run. Slow (12 s of simulation): the
    spec is held by the test above, the manoeuvre by ``tests/controllers/test_limb.py``."""
    code, out, err = _main(["run", "--gait", "stand", "--lift-leg", "HL", "--json"], capsys)
    assert code == 0, err
    result = _strict_json(out)
    assert result["duration_s"] == 12 and not result["fell"] and result["max_tilt_deg"] < 5.0
    assert result["commanded_speed_mps"] == 0.0 and result["settings"]["lift_leg"] == "HL"
    assert result["solver_failures"] == 0


def test_help_lists_gaits_task_options_and_explains_seed_and_push_time(capsys):
    from cheetah3_gym.controllers.gait import GAITS

    assert set(cli_run.GAIT_NAMES) == set(GAITS) and len(cli_run.GAIT_NAMES) == len(GAITS)
    with pytest.raises(SystemExit):
        cli.main(["run", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "gaits ready to use" in text
    # Every registered gait is tuned now (tests/controllers/test_gaits_closed_loop.py).
    assert ("not tuned on this plant" in text) == bool(cli_run.UNTUNED_GAITS)
    for name in cli_run.UNTUNED_GAITS:
        assert f" {name} " in text
    for name in cli_run.READY_GAITS:
        assert f" {name} " in text
    for name in cli_run.TASK_OPTIONS:
        assert "--" + name.replace("_", "-") in text
    assert "--seed SEED seed of everything random" in text
    assert "--push-time S when the push starts" in text
    assert "cheetah3 envs" in text


def test_top_level_help_names_the_gaits_and_subcommands(capsys):
    with pytest.raises(SystemExit):
        cli.main(["--help"])
    text = " ".join(capsys.readouterr().out.split())
    assert "gaits ready to use: stand, trot, trot-run, bound, pace, pronk, gallop, walk" in text
    assert "not tuned" not in text
    assert " run " in text and " envs " in text and " reproduce " in text


def test_envs_lists_every_id_and_keyword(capsys):
    from cheetah3_gym.envs import ENV_IDS
    from cheetah3_gym.envs.rope_pull import RopePullEnv

    code, out, _ = _main(["envs", "--json"], capsys)
    assert code == 0
    records = _strict_json(out)
    assert [r["id"] for r in records] == list(ENV_IDS)
    rope = next(r for r in records if r["id"] == "Cheetah3/RopePull-v0")
    assert set(rope["keywords"]) == RopePullEnv.valid_keywords()
    assert rope["keywords"]["strength"] == [105.0, 205.0]  # the defaults the env runs with
    assert records[0]["keywords"]["operator_gain"] == 0.5
    code, out, _ = _main(["envs"], capsys)
    assert code == 0 and "Cheetah3/Stairs-v0" in out and "rise=0.178" in out


def test_subcommands_come_from_the_registry():
    ap = cli.build_parser()
    sub = next(a for a in ap._actions if a.dest == "command")
    assert list(sub.choices)[:2] == ["run", "envs"] and {"score", "leaderboard"} <= set(sub.choices)
    assert all(hasattr(__import__(m, fromlist=["add_parser"]), "add_parser") for m in cli.SUBCOMMANDS)


def test_other_subcommands_can_share_the_task_options():
    import argparse

    p = cli.Parser(prog="cheetah3 other")
    cli_run.add_task_options(p)
    args = p.parse_args(["--rise", "0.15", "--strength", "10,20", "--set", "sensor_noise=false"])
    assert cli_run.task_keywords(args) == {"rise": 0.15, "strength": (10.0, 20.0), "sensor_noise": False}
    with pytest.raises(cli.CommandError, match="rise is given twice"):
        cli_run.task_keywords(p.parse_args(["--rise", "0.1", "--set", "rise=0.2"]))
    assert isinstance(p, argparse.ArgumentParser) and "steps" in cli.TASK_INTS
    assert cli._parse_value("true") is True  # the same reader as --set
