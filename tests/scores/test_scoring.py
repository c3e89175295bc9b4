import json
import math
from pathlib import Path

import pytest
from hypothesis import example, given, settings
from hypothesis import strategies as st

from cheetah3_gym.scores.protocol import TASK_NAMES
from cheetah3_gym.scores.scoring import TASK_SCORES, episode_score

DATA = json.loads((Path(__file__).parent / "data" / "episode_metrics.json").read_text())["episodes"]


def _episodes(task=None, entry=None):
    return [e for e in DATA if (task is None or e["task"] == task) and (entry is None or e["entry"] == entry)]


def test_every_task_has_a_score():
    assert set(TASK_SCORES) == set(TASK_NAMES)
    for task in TASK_NAMES:
        assert "W = " in TASK_SCORES[task].__doc__ and "energy" in TASK_SCORES[task].__doc__


@pytest.mark.parametrize("task", TASK_NAMES)
def test_reference_scores_high_with_room_above(task):
    (ep,) = _episodes(task, "reference")
    s = episode_score(task, ep["metrics"])
    assert 75.0 <= s <= 90.0


@pytest.mark.parametrize("task", TASK_NAMES)
def test_failures_score_below_successes_and_null_scores_low(task):
    """Recorded episodes (reference, balance QP, contact detection off, standing):
    every failure (fall) scores below every success of the task, by at least 40 points;
    the standing null policy scores under 20."""
    eps = _episodes(task)
    ok = [episode_score(task, e["metrics"]) for e in eps if e["metrics"]["success"]]
    bad = [episode_score(task, e["metrics"]) for e in eps if not e["metrics"]["success"]]
    assert ok and bad
    assert max(bad) + 40.0 < min(ok)
    (null,) = _episodes(task, "null")
    assert episode_score(task, null["metrics"]) < 20.0


def test_the_worse_controllers_fail_where_the_reference_succeeds():
    """On the recorded seed the balance QP falls on the treadmill and contact detection
    off falls on the stairs under pulls: their scores there are far below the reference's."""
    ref = {e["task"]: episode_score(e["task"], e["metrics"]) for e in _episodes(entry="reference")}
    qp = episode_score("treadmill", _episodes("treadmill", "qp")[0]["metrics"])
    ncd = episode_score(
        "rope_pull_stairs", _episodes("rope_pull_stairs", "no_contact_detection")[0]["metrics"]
    )
    assert qp < ref["treadmill"] - 50 and ncd < ref["rope_pull_stairs"] - 50


@pytest.mark.parametrize("task", TASK_NAMES)
def test_diverged_and_policy_failures_score_zero(task):
    (ep,) = _episodes(task, "reference")
    assert episode_score(task, {**ep["metrics"], "diverged": True}) == 0.0
    assert episode_score(task, {**ep["metrics"], "policy_failure": "NaN action"}) == 0.0


@pytest.mark.parametrize("task", TASK_NAMES)
def test_better_tracking_and_energy_score_higher(task):
    (ep,) = _episodes(task, "reference")
    m = ep["metrics"]
    base = episode_score(task, m)
    assert episode_score(task, {**m, "cot": m["cot"] * 0.7}) > base
    if task in ("treadmill", "rope_pull"):
        assert episode_score(task, {**m, "velocity_rmse_mps": m["velocity_rmse_mps"] * 0.5}) > base
    else:
        faster = {**m, "time_to_success_s": m["time_to_success_s"] * 0.8}
        assert episode_score(task, faster) > base


@pytest.mark.parametrize("task", TASK_NAMES)
def test_missing_metrics_count_as_worst(task):
    (ep,) = _episodes(task, "reference")
    m = dict(ep["metrics"])
    base = episode_score(task, m)
    for key in ("cot", "velocity_rmse_mps", "time_to_success_s", "max_offset_m", "displacement_m"):
        if key in m:
            assert episode_score(task, {**m, key: None}) <= base
            assert episode_score(task, {**m, key: float("nan")}) <= base
    assert episode_score(task, {}) == 0.0


metric_values = st.one_of(
    st.none(), st.floats(allow_nan=True, allow_infinity=True), st.integers(-5, 100), st.booleans()
)


@settings(max_examples=200, deadline=None)
@example(task="treadmill", over={"velocity_rmse_mps": 4e153})  # once overflowed (err/σ)²
@given(
    task=st.sampled_from(TASK_NAMES),
    over=st.dictionaries(
        st.sampled_from(
            [
                "cot",
                "velocity_rmse_mps",
                "max_offset_m",
                "time_to_success_s",
                "max_x_m",
                "platform_x_m",
                "pulls",
                "pulls_completed",
                "distance_m",
                "displacement_m",
                "success",
                "diverged",
                "speed_error_at_2.5",
            ]
        ),
        metric_values,
    ),
)
def test_scores_stay_in_range_for_any_metrics(task, over):
    (ep,) = _episodes(task, "reference")
    s = episode_score(task, {**ep["metrics"], **over})
    assert math.isfinite(s) and 0.0 <= s <= 100.0


def test_bad_arguments():
    with pytest.raises(ValueError, match="task_name = 'swim': expected one of"):
        episode_score("swim", {})
    with pytest.raises(ValueError, match="expected a mapping"):
        episode_score("stairs", [1, 2])
