"""The private split: seeds from the keeper's secret, a commitment on the card, no seed."""

from __future__ import annotations

import json

import pytest

from cheetah3_gym.scores.private import (
    MIN_SECRET_BYTES,
    PRIVATE_SEED_MIN,
    PrivateSplit,
    commitment,
    read_secret,
    verify_published_secret,
)
from cheetah3_gym.scores.protocol import load_protocol

SECRET = bytes.fromhex("5c" * 32)


def test_seeds_are_deterministic_distinct_and_apart_from_every_public_seed():
    v1 = load_protocol("v1")
    a, b = PrivateSplit(SECRET).seeds(v1), PrivateSplit(SECRET).seeds(v1)
    assert a == b
    other = PrivateSplit(SECRET[:-1] + b"\x00").seeds(v1)
    public = {s for p in ("v1", "smoke") for t in load_protocol(p).tasks for s in t.seeds}
    for t in v1.tasks:
        assert len(a[t.name]) == t.episodes == len(set(a[t.name]))
        assert all(PRIVATE_SEED_MIN <= s < 2 * PRIVATE_SEED_MIN for s in a[t.name])
        assert not set(a[t.name]) & public
        assert not set(a[t.name]) & set(other[t.name])  # another secret, other seeds
    assert a["treadmill"] != a["stairs"]  # tasks do not share seeds


def test_the_secret_file_is_checked(tmp_path):
    short = tmp_path / "short"
    short.write_bytes(b"x" * (MIN_SECRET_BYTES - 1) + b"\n")
    with pytest.raises(ValueError, match=f"expected at least {MIN_SECRET_BYTES}"):
        read_secret(short)
    with pytest.raises(ValueError, match="regular file"):
        read_secret(tmp_path)
    with pytest.raises(ValueError, match="cannot read"):
        read_secret(tmp_path / "missing")
    ok = tmp_path / "ok"
    ok.write_text(SECRET.hex() + "\n")
    assert read_secret(ok) == SECRET.hex().encode()
    assert "5c5c" not in repr(PrivateSplit(read_secret(ok)))


def test_a_private_card_holds_the_commitment_not_the_seeds(tmp_path, tiny_protocol):
    """Scored twice with the same secret the card is the same; no seed and no secret is in
    it; the published secret re-derives the seeds and must match the commitment. On the
    tiny protocol's treadmill episode (every task's seeds are
    test_seeds_are_deterministic_distinct_and_apart_from_every_public_seed's)."""
    from cheetah3_gym.scores.card import build_card, comparable
    from cheetah3_gym.scores.entries import load_entry
    from cheetah3_gym.scores.evaluate import evaluate
    from cheetah3_gym.scores.protocol import protocol_from_dict

    tiny, _ = tiny_protocol
    protocol = protocol_from_dict(
        {**tiny.data, "tasks": [t for t in tiny.data["tasks"] if t["name"] == "treadmill"]}
    )
    split = PrivateSplit(SECRET)
    seeds = split.seeds(protocol)
    entry = load_entry("null", protocol)
    cards = []
    for _ in range(2):
        eps, run = evaluate(protocol, entry, workers=1, seeds=seeds)
        cards.append(build_card(protocol, entry, eps, run, split=split.record, provenance={}))
    assert comparable(cards[0]) == comparable(cards[1])
    card = cards[0]
    assert card["split"] == {"kind": "private", "scheme": "hmac-sha256/1", "commitment": commitment(SECRET)}
    assert all(e["seed"] is None for e in card["episodes"])
    text = json.dumps(card)
    for s in (s for task_seeds in seeds.values() for s in task_seeds):
        assert str(s) not in text
    assert SECRET.hex() not in text and commitment(SECRET) != SECRET.hex()
    with pytest.raises(ValueError, match="does not match"):
        verify_published_secret(b"y" * 32, {**card, "protocol": {"name": "v1", "hash": ""}})


def test_published_secret_rederives_a_shipped_protocols_seeds():
    v1 = load_protocol("v1")
    card = {"split": PrivateSplit(SECRET).record, "protocol": {"name": "v1", "hash": v1.hash}}
    assert verify_published_secret(SECRET, card) == PrivateSplit(SECRET).seeds(v1)


def test_score_cli_scores_on_the_private_split(tmp_path, tiny_protocol, capsys):
    from cheetah3_gym.app.cli import main

    _, path = tiny_protocol
    secret = tmp_path / "secret"
    secret.write_text(SECRET.hex())
    out = tmp_path / "card.json"
    one = json.loads(path.read_text())
    one["tasks"] = one["tasks"][1:]  # one treadmill episode
    path.write_text(json.dumps(one))
    rc = main(
        [
            "score",
            "null",
            "--protocol",
            str(path),
            "--workers",
            "1",
            "--private-seeds",
            str(secret),
            "--out",
            str(out),
            "--db",
            str(tmp_path / "db.sqlite"),
        ]
    )
    assert rc == 0
    card = json.loads(out.read_text())
    assert card["split"]["commitment"] == commitment(SECRET.hex().encode())
    assert "private seeds" in capsys.readouterr().out
    short = tmp_path / "short"
    short.write_text("abc")
    assert main(["score", "null", "--protocol", str(path), "--private-seeds", str(short)]) == 2
    assert "expected at least 32" in capsys.readouterr().err
