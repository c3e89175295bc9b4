"""The installed names: a wheel of the working tree puts everything under ``cheetah3_gym/``
with its package data, and, installed into a fresh venv, imports as ``cheetah3_gym.*`` only
and makes an environment by its module-qualified id.

Slow (about 30 s: the build, and numba compiling the env's kernels afresh in the venv):
``python -m pytest -m slow tests/architecture/test_wheel.py``."""

import importlib.util
import pathlib
import shutil
import subprocess
import sys
import tomllib
import zipfile

import pytest

REPO = pathlib.Path(__file__).resolve().parents[2]

pytestmark = pytest.mark.slow


def _package_folders() -> dict[str, pathlib.Path]:
    spec = importlib.util.spec_from_file_location("lint_imports", REPO / ".ci" / "lint_imports.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module.package_folders(REPO)


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> pathlib.Path:
    """A wheel built from a copy of the working tree's package folders (so the build leaves
    nothing in the checkout)."""
    tmp = tmp_path_factory.mktemp("wheel")
    src = tmp / "src"
    src.mkdir()
    for name in ("pyproject.toml", "README.md", "LICENSE"):
        shutil.copy2(REPO / name, src / name)
    for top in sorted({f.relative_to(REPO).parts[0] for f in _package_folders().values()}):
        shutil.copytree(REPO / top, src / top, ignore=shutil.ignore_patterns("__pycache__"))
    command = [sys.executable, "-m", "pip", "wheel", "--no-deps", "--no-build-isolation", "-q"]
    subprocess.run([*command, "-w", str(tmp / "dist"), str(src)], check=True, capture_output=True)
    (built,) = (tmp / "dist").glob("cheetah3_gym-*.whl")
    return built


def test_the_wheel_holds_one_namespace_and_the_package_data(wheel):
    names = set(zipfile.ZipFile(wheel).namelist())
    assert {n.split("/")[0] for n in names} == {"cheetah3_gym", "cheetah3_gym-0.1.0.dist-info"}
    assert any(n.startswith("cheetah3_gym-0.1.0.dist-info/") and n.endswith("/LICENSE") for n in names)
    folders = _package_folders()
    tool = tomllib.loads((REPO / "pyproject.toml").read_text())["tool"]["setuptools"]
    counts = {}
    for package, patterns in tool["package-data"].items():
        where, folder = package.replace(".", "/"), folders[package]
        files = [p for pattern in patterns for p in folder.glob(pattern)]
        missing = [str(p) for p in files if f"{where}/{p.relative_to(folder).as_posix()}" not in names]
        assert missing == [], package
        counts[package] = len(files)
    assert counts["cheetah3_gym.scores"] >= 10 and counts["cheetah3_gym.training"] >= 3
    assert counts["cheetah3_gym.app.cheetah3_lcm"] >= 3
    for sub in ("protocols/v1.json", "entries/cards/v1/reference.json"):
        assert f"cheetah3_gym/scores/{sub}" in names
    for package, folder in folders.items():  # every module of every package
        where = package.replace(".", "/")
        assert {f"{where}/{p.name}" for p in folder.glob("*.py")} <= names, package


def test_the_installed_wheel_imports_under_its_namespace_only(wheel, tmp_path):
    """In a fresh venv (system site-packages for the dependencies, the wheel without them),
    run from a folder that is not the checkout."""
    venv = tmp_path / "venv"
    make = [sys.executable, "-m", "venv", "--system-site-packages", "--without-pip", str(venv)]
    subprocess.run(make, check=True)
    python = venv / "bin" / "python"
    install = [str(python), "-m", "pip", "install", "-q", "--no-deps", "--ignore-installed", "--no-compile"]
    subprocess.run([*install, str(wheel)], check=True, capture_output=True)
    code = (
        "import importlib, sys\n"
        "import cheetah3_gym, cheetah3_gym.envs\n"
        "print(cheetah3_gym.__file__)\n"
        "print(cheetah3_gym.envs.__file__)\n"
        "for name in ('envs', 'controllers', 'scores', 'training', 'plant', 'app'):\n"
        "    try:\n"
        "        importlib.import_module(name)\n"
        "        print('imported', name)\n"
        "    except ModuleNotFoundError:\n"
        "        pass\n"
        "import gymnasium as gym\n"
        "env = gym.make('cheetah3_gym:Cheetah3/Flat-v0')\n"
        "obs, _ = env.reset(seed=0)\n"
        "print(type(env.unwrapped).__name__, obs.shape)\n"
    )
    out = subprocess.run([str(python), "-c", code], cwd=tmp_path, capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-3000:]
    assert "imported" not in out.stdout  # no generic top-level name
    package, envs, made = out.stdout.strip().split("\n")
    site = venv.resolve()
    assert pathlib.Path(package).resolve().is_relative_to(site), package
    assert pathlib.Path(envs).resolve().is_relative_to(site), envs
    assert made.startswith("FlatEnv (")
    command = [str(venv / "bin" / "cheetah3"), "--help"]
    cli = subprocess.run(command, cwd=tmp_path, capture_output=True, text=True)
    assert cli.returncode == 0 and "train" in cli.stdout, cli.stderr[-2000:]
