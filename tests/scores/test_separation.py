"""The episode scores on v1's own tasks and seeds (slow: about 1 minute of two cores).

Measured on v1's cards: the balance-QP trot does better than the convex-MPC reference
(success 86 % [82, 90] against 74 % [69, 79]), so it cannot serve as the visibly worse
controller. On the stairs under pulls, contact detection off is worse than the reference:
on these 16 seeds 10 successes and a mean score of 55 against 12 and 65 (3 seeds, as this
test once used, flip with any change to the trajectories). The standing null entry scores
lowest everywhere."""

import copy

import numpy as np
import pytest

from cheetah3_gym.scores.entries import load_entry
from cheetah3_gym.scores.evaluate import evaluate
from cheetah3_gym.scores.protocol import load_protocol, protocol_from_dict


def _sub_v1(tasks, n):
    data = copy.deepcopy(load_protocol("v1").data)
    data["frozen"] = False
    data.pop("hash")
    data["tasks"] = [t for t in data["tasks"] if t["name"] in tasks]
    for t in data["tasks"]:
        t["seeds"] = t["seeds"][:n]
        t["episodes"] = n
    return protocol_from_dict(data)


@pytest.mark.slow
def test_scores_separate_contact_detection_off_and_null_on_the_stairs_under_pulls():
    protocol = _sub_v1(("rope_pull_stairs",), 16)
    scores = {}
    for name in ("reference", "no_contact_detection", "null"):
        eps, _ = evaluate(protocol, load_entry(name, protocol), workers=2)
        for e in eps:
            print(name, e["seed"], round(e["score"], 1), e["success"], e["metrics"]["termination"])
            # Success weighs most: a success scores above 60, a failure below 40.
            assert (e["score"] > 60) if e["success"] else (e["score"] < 40)
        scores[name] = float(np.mean([e["score"] for e in eps]))
    assert scores["reference"] > scores["no_contact_detection"] + 5
    assert scores["null"] < 15 < scores["no_contact_detection"]
