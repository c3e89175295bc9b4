import copy
import json

import pytest

from cheetah3_gym.scores.protocol import (
    TASK_NAMES,
    ProtocolError,
    available_protocols,
    load_protocol,
    protocol_from_dict,
    protocol_hash,
)


def test_shipped_protocols_load_with_their_tasks():
    assert {"v1", "smoke"} <= set(available_protocols())
    v1 = load_protocol("v1")
    assert v1.frozen and v1.version == 1 and v1.policy_rate == 50.0
    assert v1.task_names == TASK_NAMES
    assert [t.env_id for t in v1.tasks] == [
        "Cheetah3/Treadmill-v0",
        "Cheetah3/Stairs-v0",
        "Cheetah3/RopePull-v0",
        "Cheetah3/RopePull-v0",
    ]
    assert v1.task("rope_pull_stairs").kwargs["terrain"] == "stairs"
    assert all(t.episodes == 64 and len(set(t.seeds)) == 64 for t in v1.tasks)
    # v1 seeds are apart from the calibration seeds 0-39 of the task docstrings.
    assert min(min(t.seeds) for t in v1.tasks) >= 40
    assert v1.hash == v1.data["hash"] == protocol_hash(v1.data)
    smoke = load_protocol("smoke")
    assert smoke.task_names == TASK_NAMES and smoke.n_episodes == 8 and not smoke.frozen


def test_v1_sizing_separates_ten_points_pooled():
    """The module docstring's calculation: non-overlapping 95 % Wilson intervals of the
    pooled success rate for 0.85 against 0.75 with v1's episode count."""
    from cheetah3_gym.scores.stats import wilson_interval

    n = load_protocol("v1").n_episodes
    hi_lo, _ = wilson_interval(round(0.85 * n), n)
    _, lo_hi = wilson_interval(round(0.75 * n), n)
    assert lo_hi < hi_lo
    m = n // 2
    assert wilson_interval(round(0.75 * m), m)[1] > wilson_interval(round(0.85 * m), m)[0]


def test_v1_task_keywords_build_their_envs():
    """Every v1 task's keywords are ones its environment accepts (and v1 names every
    calibrated default explicitly, so the hash covers them)."""
    import gymnasium as gym
    from gymnasium.envs.registration import load_env_creator

    import cheetah3_gym.registration  # noqa: F401

    for t in load_protocol("v1").tasks:
        cls = load_env_creator(gym.spec(t.env_id).entry_point)
        assert set(t.kwargs) <= cls.valid_keywords(), t.name


@pytest.mark.parametrize("protocol", ["v1", "smoke"])
def test_hash_changes_when_any_task_keyword_changes(protocol):
    data = load_protocol(protocol).data
    base = protocol_hash(data)
    seen = {base}
    for i, task in enumerate(data["tasks"]):
        for key, value in task["kwargs"].items():
            d = copy.deepcopy(data)
            if isinstance(value, bool):
                new = not value
            elif isinstance(value, (int, float)):
                new = value + 1
            elif isinstance(value, list):
                new = value[:-1] + [value[-1] + 0.5]
            else:
                new = value + "x"
            d["tasks"][i]["kwargs"][key] = new
            h = protocol_hash(d)
            assert h not in seen, (task["name"], key)
            seen.add(h)
        for key in ("episodes", "env_id"):
            d = copy.deepcopy(data)
            d["tasks"][i][key] = d["tasks"][i][key] + (1 if key == "episodes" else "x")
            assert protocol_hash(d) != base
    d = copy.deepcopy(data)
    d["policy_rate"] = 100.0
    assert protocol_hash(d) != base


def test_frozen_protocol_refuses_changed_content(tmp_path):
    data = copy.deepcopy(load_protocol("v1").data)
    data["tasks"][1]["kwargs"]["rise"] = 0.15
    path = tmp_path / "v1.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ProtocolError, match="frozen protocol 'v1' changed.*new version"):
        load_protocol(str(path))
    data["hash"] = protocol_hash(data)  # a new version records its own hash
    data["name"], data["version"] = "v2", 2
    data["hash"] = protocol_hash(data)
    assert protocol_from_dict(data).task("stairs").kwargs["rise"] == 0.15
    assert load_protocol("v1").task("stairs").kwargs["rise"] == 0.178  # the old one still loads


@pytest.mark.parametrize(
    "change, message",
    [
        (lambda d: d["tasks"][0].update(name="swim"), "name = 'swim': expected one of"),
        (lambda d: d["tasks"][0].update(episodes=3), "episodes >= 1 and that many"),
        (lambda d: d["tasks"][0].update(seeds=[0, 0]), "seeds repeat"),
        (lambda d: d.update(policy_rate=-5), r"policy_rate = -5: expected a number in \[1, 1000\]"),
        (lambda d: d.update(colour="red"), "unknown keys \\['colour'\\]"),
        (lambda d: d.update(format="x"), "format = 'x'"),
    ],
)
def test_bad_protocols_are_refused_with_the_reason(change, message):
    d = copy.deepcopy(load_protocol("smoke").data)
    change(d)
    with pytest.raises(ProtocolError, match=message):
        protocol_from_dict(d)


def test_unknown_protocol_name():
    with pytest.raises(ProtocolError, match="no such protocol: expected one of \\['smoke', 'v1', 'v2'\\]"):
        load_protocol("v9")


def test_entry_keywords_are_checked():
    p = load_protocol("v1")
    p.check_entry_kwargs({"controller": "qp", "contact_detection": False, "gait": "stand"})
    with pytest.raises(ValueError, match="keyword 'sensor_noise' is not one an entry may set"):
        p.check_entry_kwargs({"sensor_noise": False})
    with pytest.raises(ValueError, match="controller = 'pid' is not allowed"):
        p.check_entry_kwargs({"controller": "pid"})
    with pytest.raises(ValueError, match="contact_detection = 0 is not allowed"):
        p.check_entry_kwargs({"contact_detection": 0})
