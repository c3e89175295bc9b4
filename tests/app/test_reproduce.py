"""``cheetah3 reproduce``: every experiment, figure and table of the report.

The report generator runs in-process on its smallest settings (``reproduce.SMOKE``: every
job of the plan, about a second of simulation each) for the content checks, its text
rendered again through the command line (``--rerender``); the whole ``--quick`` report from
the command line, as a user runs it (minutes), is a slow test."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from cheetah3_gym.app import cli
from cheetah3_gym.app import reproduce as rp
from cheetah3_gym.controllers.limb import LEG_ABOVE_BODY_DURATIONS


def test_force_capability_meets_the_papers_claims():
    """Sec. II-B: over 700 N with the leg folded, over 1000 N at 70 % extension."""
    fc = rp.force_capability()
    ext = np.array(fc["extension"])
    f70 = np.interp(0.70, ext, fc["force_n"])
    assert 1000.0 < f70 < 1200.0
    assert 700.0 < fc["force_n"][0] and 700.0 < fc["folded_limit_n"] < 800.0
    assert set(fc["limiting_joint"]) == {"knee"}  # foot under the hip: the knee carries it
    assert np.all(np.diff(fc["force_n"]) > 0)  # straighter legs push harder


def test_the_plan_covers_every_experiment():
    keys = [k for k, _, _ in rp.plan(rp.QUICK)]
    assert len(keys) == len(set(keys))
    for prefix in (
        "fig5/trot-qp/",
        "fig5/trot-mpc/",
        "fig5/bound-mpc/",
        "fig5/pace-mpc/",
        "ladder/gallop/",
        "command/lateral",
        "command/yaw",
        "kick/",
        "power/stand",
        "posture/knees-backward",
        "transition/",
        "posture/yaw",
        "posture/legs-above",
        "stance-height/",
        "posture/roll",
        "posture/pitch-down",
        "stairs/",
        "rope-stairs/",
    ):
        assert any(k.startswith(prefix) for k in keys), prefix
    from cheetah3_gym.controllers.gait import GAITS

    moving = {n for n, g in GAITS.items() if not g.is_standing}
    assert moving <= set(rp.QUICK.ladders) and moving <= set(rp.FULL.ladders)


def test_the_report_has_every_figure_and_table(tmp_path):
    pytest.importorskip("matplotlib")
    # In this process: the worker pool (spawned processes: forks of a process that may have
    # rendered can hang) is test_the_quick_report_from_the_command_line's, with two workers.
    a = rp.reproduce(str(tmp_path), rp.SMOKE, workers=1, progress=False)
    for name in rp.FIGURES:
        path = tmp_path / "figures" / name
        assert path.stat().st_size > 2000, name
    md = (tmp_path / "report.md").read_text()
    for heading in (
        "## Fig. 5",
        "### Where the power goes",
        "## Sec. II-B",
        "## Gaits and speeds",
        "### Kick recovery",
        "## Sec. IV-C",
        "## Fig. 6",
        "## Sec. III-A",
    ):
        assert heading in md, heading
    for name in rp.FIGURES:
        assert f"figures/{name}" in md
    html = (tmp_path / "report.html").read_text()
    assert html.count("<table>") == md.count("\n|---") and "<img" in html
    data = json.loads((tmp_path / "results.json").read_text())
    # Simulated beside the paper: the trot's lowest CoT and its ratio to 0.45.
    trot = data["fig5"]["trot-mpc"]
    assert trot["falls"] == 0 and 0.2 < trot["min_cot"] < 3.0
    assert "| trot-mpc |" in md and f"{trot['min_cot'] / 0.45:.2f}" in md
    # Perception measured per gait run (every gait: the --quick test) and on the stairs.
    assert set(a["perception"]) == set(rp.SMOKE.ladders) | {"stairs"}
    for name, pc in a["perception"].items():
        assert math.isfinite(pc["velocity_rmse_mps"]) and pc["velocity_rmse_mps"] < 0.3, name
    assert a["power_budget"]["stand"]["copper_w"][2] > 100.0  # the knees hold the stand
    # The stance-height sweep: the same trot standing taller costs less (knee copper loss).
    sh = a["stance_height"]
    low, high = sh["0.45"]["1.0"], sh["0.55"]["1.0"]
    assert not low["fell"] and not high["fell"]
    assert high["power_w"] < 0.9 * low["power_w"] and high["copper_w"] < low["copper_w"]
    assert "### Stance height" in md
    # Fig. 6b/6c: the poses and the leg above the body, reached and tabled. The leg goes
    # straight up above the trunk (thigh within 14° of straight up), bends its knee both
    # ways and comes back into the contact set; the trunk stays within a few degrees (the
    # default run's check of the manoeuvre: tests/controllers/test_limb.py's, on seed 1, is slow).
    legs = a["stand_moves"]["legs-above"]
    assert legs["finished"] and not legs["fell"] and legs["highest_hip_rad"] < -2.9
    assert legs["qp_failures"] == 0 and legs["stand_fallbacks"] == 0
    assert legs["knee_range_rad"][0] < -1.2 and legs["knee_range_rad"][1] > 2.0
    assert legs["joint_rms_error_rad"] < 0.05 and legs["joint_max_error_rad"] < 0.1
    assert legs["max_tilt_free_deg"] < 5.0 and legs["max_tilt_deg"] < 6.0
    assert legs["free_s"] == pytest.approx(sum(LEG_ABOVE_BODY_DURATIONS) + 1.0, abs=0.01)
    assert abs(legs["final_height_m"] - legs["start_height_m"]) < 0.01
    assert "| front-right leg above the body |" in md and "| pose `roll` |" in md
    # The command line renders the same text again from results.json.
    (tmp_path / "report.md").unlink()
    assert cli.main(["reproduce", "--rerender", "--out", str(tmp_path)]) == 0
    assert (tmp_path / "report.md").read_text() == md


def test_bad_workers_are_refused(capsys):
    """In this process (``python -m cheetah3_gym.app.cli`` itself is tests/cli/test_cli.py's
    and the slow --quick test's)."""
    assert cli.main(["reproduce", "--workers", "0"]) == 2
    assert "--workers 0: expected a positive integer" in capsys.readouterr().err


@pytest.mark.slow
def test_the_quick_report_from_the_command_line(tmp_path):
    """``cheetah3 reproduce --quick`` end to end (minutes with two workers): every figure,
    the gait table beside the MPC paper's figures, the Fig. 6 manoeuvres. Slow: the
    in-process smoke report above holds every experiment, figure and table."""
    pytest.importorskip("matplotlib")
    out = subprocess.run(
        [
            sys.executable,
            "-m",
            "cheetah3_gym.app.cli",
            "reproduce",
            "--quick",
            "--workers",
            "2",
            "--out",
            str(tmp_path),
        ],
        check=False,
        capture_output=True,
        text=True,
        timeout=600,
    )
    assert out.returncode == 0, out.stderr[-2000:]
    assert "report written to" in out.stdout
    for name in rp.FIGURES:
        assert (tmp_path / "figures" / name).stat().st_size > 2000, name
    md = (tmp_path / "report.md").read_text()
    assert "Generated by `cheetah3 reproduce --quick` (quick settings" in md
    for row in ("| rotary gallop (`gallop`) |", "| bound (`bound`) |", "| front-right leg above the body |"):
        assert row in md, row
    data = json.loads((tmp_path / "results.json").read_text())
    assert data["settings"]["name"] == "quick"
    assert data["gaits"]["gallop"]["top_command_mps"] >= 2.5
    # Perception measured on every gait (the smoke report runs one) and on the stairs.
    assert set(data["perception"]) == set(rp.QUICK.ladders) | {"stairs"}
    for name, pc in data["perception"].items():
        assert pc["velocity_rmse_mps"] is not None and pc["velocity_rmse_mps"] < 0.3, name
    assert data["stand_moves"]["legs-above"]["finished"]
