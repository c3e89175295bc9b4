"""Card provenance: what it records, that it leaks no machine paths, and what differs."""

from __future__ import annotations

import copy
import json
import platform
import socket

from cheetah3_gym.scores import provenance


def test_collect_records_versions_cpu_and_protocol_hash_without_machine_names():
    p = provenance.collect("abc123")
    assert p["protocol_hash"] == "abc123"
    assert p["python"] == platform.python_version()
    assert set(p["packages"]) == set(provenance.PACKAGES)
    assert p["packages"]["numpy"] != provenance.NOT_INSTALLED
    assert p["cpu"]["numba"]["host_cpu_name"] != provenance.UNKNOWN
    assert set(p["cpu"]["flags"]) <= set(provenance.CPU_FLAGS)
    assert "bit-identical" in p["bit_exact"]
    text = json.dumps(p)  # JSON-ready, and no host name or path in it
    values = [v for v in provenance._flatten(p).values() if isinstance(v, str)]
    assert socket.gethostname() not in values and platform.node() not in values
    assert not any(v.startswith(("/", "~")) for v in values)
    assert "/work" not in text and "/home" not in text and "/root" not in text


def test_a_missing_package_reads_not_installed(monkeypatch):
    monkeypatch.setattr(provenance, "PACKAGES", ("numpy", "no-such-distribution-xyz"))
    assert provenance.package_versions()["no-such-distribution-xyz"] == provenance.NOT_INSTALLED


def test_differences_name_every_version_and_cpu_feature_that_differs():
    a = provenance.collect("h")
    assert provenance.differences(a, copy.deepcopy(a)) == []
    b = copy.deepcopy(a)
    b["packages"]["mujoco"] = "0.0.1"
    b["cpu"]["flags"] = sorted(set(a["cpu"]["flags"]) ^ {"avx512f"})
    b["cpu"]["numba"]["NUMBA_CPU_NAME"] = "generic"
    b["bit_exact"] = "another statement"  # the text is not compared
    lines = provenance.differences(a, b)
    assert len(lines) == 3, lines
    assert any(line.startswith("packages.mujoco:") and "0.0.1" in line for line in lines)
    assert any(line.startswith("cpu.flags:") and "avx512f" in line for line in lines)
    assert any("NUMBA_CPU_NAME" in line and "generic" in line for line in lines)
