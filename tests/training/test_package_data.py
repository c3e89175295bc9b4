"""Every data file the packages read at run time is declared as package data, so a wheel
(``pip install .``, not only the editable install) carries the training configs, the
protocols, the entries with their ONNX models and the cards."""

import fnmatch
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]

#: Files read at run time, by package: what must ship.
READ_AT_RUN_TIME = {
    "training": ["configs/*.toml"],
    "scores": ["protocols/*.json", "entries/*.json", "entries/*.onnx", "entries/cards/*/*.json"],
}


def _declared() -> dict[str, list[str]]:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return cfg["tool"]["setuptools"]["package-data"]


@pytest.mark.parametrize("package", sorted(READ_AT_RUN_TIME))
def test_run_time_data_is_package_data(package):
    declared = _declared().get(f"cheetah3_gym.{package}", [])
    files = [
        p.relative_to(ROOT / package).as_posix()
        for pattern in READ_AT_RUN_TIME[package]
        for p in (ROOT / package).glob(pattern)
    ]
    assert files, package
    missing = [f for f in files if not any(fnmatch.fnmatch(f, g) for g in declared)]
    assert not missing, f"{package}: not in [tool.setuptools.package-data]: {missing}"


def test_every_onnx_entry_has_its_sidecar_and_the_other_way_round():
    entries = ROOT / "scores" / "entries"
    onnx = {p.stem for p in entries.glob("*.onnx")}
    sidecars = {p.stem for p in entries.glob("*.json") if '"cheetah3-policy/1"' in p.read_text()}
    assert onnx and onnx == sidecars
