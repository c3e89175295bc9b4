"""The episode scores on v1's own tasks and seeds (slow: about 2 minutes of two cores).

On v1's first seeds the balance-QP trot does not do worse than the reference on the
treadmill or on the stairs under pulls (measured means of 3 episodes: QP 78 and 84,
reference 38 and 57), and contact detection off does better on the flat treadmill (91);
blind climbing under pulls is where contact detection shows: there it is visibly worse,
and the score says so. The standing null entry scores lowest everywhere."""

import copy

import numpy as np
import pytest

from scores.entries import load_entry
from scores.evaluate import evaluate
from scores.protocol import load_protocol, protocol_from_dict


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
    protocol = _sub_v1(("rope_pull_stairs",), 3)
    scores = {}
    for name in ("reference", "no_contact_detection", "null"):
        eps, _ = evaluate(protocol, load_entry(name, protocol), workers=2)
        for e in eps:
            print(name, e["seed"], round(e["score"], 1), e["success"], e["metrics"]["termination"])
            # Success weighs most: a success scores above 60, a failure below 40.
            assert (e["score"] > 60) if e["success"] else (e["score"] < 40)
        scores[name] = float(np.mean([e["score"] for e in eps]))
    assert scores["reference"] > scores["no_contact_detection"] + 10
    assert scores["null"] < 15 < scores["no_contact_detection"]
