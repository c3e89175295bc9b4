"""``training.compare``: the paired difference against the reference on the same (task,
seed) episodes is tighter than the two independent intervals, combines tasks as the
protocol weights them, and refuses an episode the reference did not run."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from cheetah3_gym.training.compare import main, paired_rows


def _records(task: str, scores, start: int = 0) -> list[dict]:
    return [
        {"task": task, "seed": start + i, "score": float(s), "success": s > 50} for i, s in enumerate(scores)
    ]


def test_paired_difference_removes_the_seed_spread():
    rng = np.random.default_rng(0)
    base = rng.uniform(10, 90, 16)  # a wide seed-to-seed spread
    ref = _records("stairs", base)
    pol = _records("stairs", base + 3.0 + rng.normal(0, 0.5, 16))
    (row,) = paired_rows(pol, ref)
    assert row["n"] == 16 and abs(row["diff"] - 3.0) < 0.5
    assert row["diff_low"] > 0  # apart from 0 ...
    independent_half = 1.96 * base.std(ddof=1) / math.sqrt(16)
    assert (row["diff_high"] - row["diff_low"]) / 2 < independent_half / 10  # ... where the intervals overlap
    assert row["policy_success"] == sum(r["success"] for r in pol)


def test_all_is_the_mean_of_the_task_means():
    ref = _records("stairs", [50, 60]) + _records("treadmill", [40, 40, 40, 40])
    pol = _records("stairs", [60, 70]) + _records("treadmill", [40, 42, 40, 42])
    rows = paired_rows(pol, ref)
    assert [r["task"] for r in rows] == ["stairs", "treadmill", "all"]
    assert rows[-1]["diff"] == pytest.approx((10.0 + 1.0) / 2)
    assert rows[-1]["n"] == 6


def test_episode_without_reference_refused():
    with pytest.raises(ValueError, match=r"policy episode \('stairs', 7\) has no reference episode"):
        paired_rows(_records("stairs", [1.0], start=7), _records("stairs", [1.0]))


def test_command_prints_every_evaluation(tmp_path, capsys):
    ev = tmp_path / "evaluations"
    ev.mkdir()
    (ev / "reference_step_0000000000.json").write_text(json.dumps(_records("stairs", [50, 60, 70])))
    (ev / "policy_step_0000204800.json").write_text(json.dumps(_records("stairs", [55, 66, 70])))
    assert main([str(tmp_path)]) == 0
    out = capsys.readouterr().out
    assert "   204800 stairs" in out and "+3.7" in out
    assert main([str(tmp_path / "none")]) == 2
    assert "no reference evaluation" in capsys.readouterr().err
