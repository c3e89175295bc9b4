"""Protocol ``v2`` and ``observe_task``: v2 is v1's four tasks on fresh seeds with the task
observed; the field is optional (v1's and smoke's hashes stay), a bool only; the scorer's
jobs carry each task's one-hot, its environments append it, and a submission's size is
checked against the larger observation."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from scores_helpers import onnx_model, write_policy

from cheetah3_gym.scores.protocol import ProtocolError, load_protocol, protocol_from_dict

V1_HASH = "bb65e695573f0a85214c3c4e84eada9f890fe3e9606e7a5e9919dd5106734a54"


def test_v2_is_v1s_tasks_on_fresh_seeds_with_the_task_observed():
    v1, v2 = load_protocol("v1"), load_protocol("v2")
    assert v2.frozen and v2.observe_task and v2.hash == v2.data["hash"]
    assert [(t.name, t.env_id, t.kwargs, t.episodes) for t in v2.tasks] == [
        (t.name, t.env_id, t.kwargs, t.episodes) for t in v1.tasks
    ]
    assert (v2.policy_rate, v2.entry_keywords, v2.bootstrap, v2.limits) == (
        v1.policy_rate,
        v1.entry_keywords,
        v1.bootstrap,
        v1.limits,
    )
    assert v2.residual_modes == (*v1.residual_modes, "gait_timing")
    fresh = {s for t in v2.tasks for s in t.seeds}
    assert fresh == set(range(5000, 5064))
    used = {s for name in ("v1", "smoke") for t in load_protocol(name).tasks for s in t.seeds}
    assert not fresh & (used | set(range(40)))  # nor the calibration seeds 0-39
    assert min(fresh) >= 40 and max(fresh) < 1_000_000  # below the training evaluation seeds


def test_protocols_without_the_field_keep_their_hashes():
    v1, smoke = load_protocol("v1"), load_protocol("smoke")
    assert v1.hash == V1_HASH and not v1.observe_task and not smoke.observe_task
    assert "observe_task" not in v1.data


@pytest.mark.parametrize("value", [1, "true", None])
def test_observe_task_must_be_a_bool(value):
    data = copy.deepcopy(load_protocol("smoke").data)
    data["observe_task"] = value
    with pytest.raises(ProtocolError, match=r"observe_task = .*: expected true or false"):
        protocol_from_dict(data)


def test_the_private_split_derives_v2s_own_seeds():
    from cheetah3_gym.scores.private import PRIVATE_SEED_MIN, PrivateSplit

    split = PrivateSplit(b"a test secret, not the keeper's: 32+ bytes")
    s1, s2 = split.seeds(load_protocol("v1")), split.seeds(load_protocol("v2"))
    assert set(s2) == set(s1) and all(len(v) == 64 for v in s2.values())
    assert all(s >= PRIVATE_SEED_MIN for v in s2.values() for s in v)
    assert not {s for v in s1.values() for s in v} & {s for v in s2.values() for s in v}


def test_jobs_carry_the_tasks_one_hot_only_under_observe_task():
    from cheetah3_gym.scores.entries import load_entry
    from cheetah3_gym.scores.evaluate import make_jobs

    for name, want in (("v1", None), ("v2", lambda i: (i, 4))):
        protocol = load_protocol(name)
        jobs = make_jobs(protocol, load_entry("reference", protocol))
        order = list(protocol.task_names)
        assert all(j.task_observation == (want and want(order.index(j.task))) for j in jobs)


def test_a_zero_residual_policys_first_step_on_v2_sees_the_one_hot(tmp_path):
    pytest.importorskip("onnxruntime")
    from cheetah3_gym.scores import evaluate as ev
    from cheetah3_gym.scores.entries import load_entry
    from cheetah3_gym.scores.policy import SubmissionError

    v1, v2 = load_protocol("v1"), load_protocol("v2")
    over = {"residual": "footholds", "obs_dim": 111}
    path = write_policy(tmp_path, "seen", onnx_model(in_dim=111), sidecar_over=over)
    with pytest.raises(SubmissionError, match=r"obs_dim = 111: the environment's observation has 107 values"):
        load_entry(path, v1)
    old = write_policy(tmp_path, "unseen", sidecar_over={"residual": "footholds"})
    one_hot = r"\(107 and the task's one-hot of 4: protocol 'v2' observes the task\)"
    with pytest.raises(
        SubmissionError,
        match=r"obs_dim = 107: the environment's observation has 111 values " + one_hot,
    ):
        load_entry(old, v2)
    entry = load_entry(path, v2)
    job = next(j for j in ev.make_jobs(v2, entry) if j.task == "stairs")
    env = ev._env_for(job)
    policy = ev._policy_for(job, env, v2.limits)
    try:
        policy.set_bounds(env.action_space.low, env.action_space.high)
        obs, _ = env.reset(seed=job.seed)
        assert obs.shape == (111,) and env.observation_space.shape == (111,)
        np.testing.assert_array_equal(obs[107:], [0.0, 1.0, 0.0, 0.0])
        action = policy(obs)
        np.testing.assert_array_equal(action, np.zeros(12))
        obs, *_ = env.step(action)
        np.testing.assert_array_equal(obs[107:], [0.0, 1.0, 0.0, 0.0])
    finally:
        ev._POLICIES.pop(job.policy_sha256).close()
        ev._ENVS.pop(ev._env_key(job)).close()
