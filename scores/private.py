"""The private split: a protocol's episodes on seeds nobody has seen.

A public protocol's seeds are in its file, and every seed that was looked at during
development (recipes probed on it, entries scored on it again and again) inflates the
learned rows that were selected on it. The private split keeps everything of the public
protocol (tasks, keywords, episode counts, bootstrap settings) but derives each episode's
seed from a secret that the leaderboard's keeper holds::

    seed(task, i) = PRIVATE_SEED_MIN + int(HMAC-SHA256(secret, "cheetah3-private-split/1\\0"
                    + protocol name + "\\0" + protocol hash + "\\0" + task + "\\0" + i)[:8]) mod 2^40

(a repeat within a task, about one in 10^10 for 64 episodes, takes the next counter
value). The seeds lie in [2^40, 2^41): apart from every protocol's public seeds and from the
training evaluation seeds (``training.config`` refuses evaluation seeds at or above
:data:`PRIVATE_SEED_MIN`). The card records a commitment to the secret,
SHA-256("cheetah3-private-split/1 commitment\\0" + secret), and no seed: HMAC-SHA256 is a
pseudo-random function, so the seeds cannot be computed without the secret, and the
commitment does not reveal it. Once the keeper publishes the secret, anyone checks that it
matches the commitment and re-derives every seed (:func:`PrivateSplit.seeds`).

The secret is a file of at least :data:`MIN_SECRET_BYTES` bytes (trailing whitespace
ignored); make one with ``python -c "import secrets; print(secrets.token_hex(32))" > FILE``.
The keeper's command: ``cheetah3 score ENTRY --protocol v1 --private-seeds FILE``.
"""

from __future__ import annotations

import hashlib
import hmac
import os
import stat
from dataclasses import dataclass
from pathlib import Path

SCHEME = "hmac-sha256/1"
MIN_SECRET_BYTES = 32
MAX_SECRET_BYTES = 4096
PRIVATE_SEED_MIN = 2**40
"""Every private seed is at or above this; public and training seeds stay below it."""
_DOMAIN = b"cheetah3-private-split/1\0"
_COMMIT_DOMAIN = b"cheetah3-private-split/1 commitment\0"


def commitment(secret: bytes) -> str:
    """The public commitment to ``secret`` (hex SHA-256 with a domain prefix)."""
    return hashlib.sha256(_COMMIT_DOMAIN + secret).hexdigest()


def read_secret(path: str | Path) -> bytes:
    """The secret in ``path``: a regular file of :data:`MIN_SECRET_BYTES` to
    :data:`MAX_SECRET_BYTES` bytes once trailing whitespace is stripped."""
    path = Path(path)
    try:
        st = os.stat(path)
    except OSError as e:
        raise ValueError(f"--private-seeds {str(path)!r}: cannot read the secret ({e.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise ValueError(f"--private-seeds {str(path)!r}: expected a regular file holding the secret")
    with open(path, "rb") as f:
        data = f.read(MAX_SECRET_BYTES + 1)
    if len(data) > MAX_SECRET_BYTES:
        raise ValueError(
            f"--private-seeds {str(path)!r}: more than {MAX_SECRET_BYTES} bytes: expected a short secret"
        )
    secret = data.rstrip()
    if len(secret) < MIN_SECRET_BYTES:
        raise ValueError(
            f"--private-seeds {str(path)!r}: a secret of {len(secret)} bytes: expected at least "
            f'{MIN_SECRET_BYTES} (make one with: python -c "import secrets; '
            'print(secrets.token_hex(32))" > FILE)'
        )
    return secret


@dataclass(frozen=True)
class PrivateSplit:
    """The private split of one protocol under one secret (module docstring)."""

    secret: bytes

    def __repr__(self) -> str:  # never print the secret
        return f"PrivateSplit(commitment={self.commitment[:16]}…)"

    @property
    def commitment(self) -> str:
        return commitment(self.secret)

    @property
    def record(self) -> dict:
        """What a card records of the split: scheme and commitment, no seed."""
        return {"kind": "private", "scheme": SCHEME, "commitment": self.commitment}

    def seed(self, protocol, task: str, index: int, counter: int = 0) -> int:
        msg = b"\0".join(x.encode() for x in (protocol.name, protocol.hash, task, str(index), str(counter)))
        digest = hmac.new(self.secret, _DOMAIN + msg, hashlib.sha256).digest()
        return PRIVATE_SEED_MIN + int.from_bytes(digest[:8], "big") % PRIVATE_SEED_MIN

    def seeds(self, protocol) -> dict[str, tuple[int, ...]]:
        """``{task: seeds}`` for every task of ``protocol``, as many as its episodes."""
        out = {}
        for t in protocol.tasks:
            seen: list[int] = []
            for i in range(t.episodes):
                counter = 0
                s = self.seed(protocol, t.name, i)
                while s in seen:
                    counter += 1
                    s = self.seed(protocol, t.name, i, counter)
                seen.append(s)
            out[t.name] = tuple(seen)
        return out


def load_split(path: str | Path) -> PrivateSplit:
    return PrivateSplit(read_secret(path))


def verify_published_secret(secret: bytes, card: dict) -> dict[str, tuple[int, ...]]:
    """Once the keeper publishes the secret: check it against a private card's commitment
    and return the seeds it derives (raise ``ValueError`` when they do not match)."""
    split = card.get("split") or {}
    if split.get("kind") != "private":
        raise ValueError("the card is not a private-split card")
    if split.get("scheme") != SCHEME:
        raise ValueError(f"split scheme {split.get('scheme')!r}: expected {SCHEME!r}")
    if commitment(secret) != split["commitment"]:
        raise ValueError("the secret does not match the card's commitment")
    from cheetah3_gym.scores.protocol import load_protocol

    protocol = load_protocol(card["protocol"]["name"])
    if protocol.hash != card["protocol"]["hash"]:
        raise ValueError("the card's protocol hash is not the shipped protocol's")
    return PrivateSplit(secret).seeds(protocol)
