"""No state hidden from the caller: the ids are registered by ``import cheetah3_gym`` (no
import hook), worker processes get their environment without the caller's changing, and no
library module writes ``os.environ``."""

import ast
import multiprocessing as mp
import os
import pathlib
import subprocess
import sys
from concurrent.futures import ProcessPoolExecutor

import pytest

import cheetah3_gym
from cheetah3_gym.processes import worker_environment
from cheetah3_gym.registration import ENVIRONMENTS

REPO = pathlib.Path(__file__).resolve().parents[2]


def _fresh(code: str) -> str:
    return subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout


def test_import_registers_the_ids_with_no_import_hook():
    """``import cheetah3_gym`` registers every id at once (string entry points: no env, no
    MuJoCo, no controllers loaded) and adds no import hook. (``gym.make`` of a
    module-qualified id, which imports the package itself: tests/envs/test_env_api.py.)"""
    out = _fresh(
        "import sys\n"
        "hooks = list(sys.meta_path)\n"
        "import cheetah3_gym, gymnasium as gym\n"
        "assert sys.meta_path == hooks, sys.meta_path\n"
        "print(sorted(k for k in gym.registry if k.startswith('Cheetah3/')))\n"
        "heavy = ('mujoco', 'cheetah3_gym.envs', 'cheetah3_gym.controllers')\n"
        "print(','.join(n for n in heavy if n in sys.modules))\n"
    )
    assert out.split("\n")[:2] == [str(sorted(ENVIRONMENTS)), ""]


def _start_environment(name: str) -> str | None:
    """The variable in this process's environment as it started (Linux: the exec block)."""
    for item in pathlib.Path("/proc/self/environ").read_bytes().split(b"\0"):
        key, _, value = item.partition(b"=")
        if key.decode() == name:
            return value.decode()
    return None


@pytest.mark.skipif(not os.path.exists("/proc/self/environ"), reason="reads /proc (Linux)")
def test_workers_start_with_their_environment_and_the_callers_is_left_alone(monkeypatch):
    """Spawned workers have OPENBLAS_NUM_THREADS=1 from their start (OpenBLAS reads it when
    numpy loads, before any pool initializer), a value the caller set wins, and the
    caller's os.environ is the same afterwards."""
    monkeypatch.delenv("OPENBLAS_NUM_THREADS", raising=False)
    before = dict(os.environ)
    ctx = mp.get_context("spawn")
    with ProcessPoolExecutor(1, mp_context=ctx) as pool:
        with worker_environment() as given:
            future = pool.submit(_start_environment, "OPENBLAS_NUM_THREADS")
        assert given == {"OPENBLAS_NUM_THREADS": "1"} and dict(os.environ) == before
        assert future.result() == "1"
    monkeypatch.setenv("OPENBLAS_NUM_THREADS", "3")
    with worker_environment() as given:
        assert given == {"OPENBLAS_NUM_THREADS": "3"}
    assert os.environ["OPENBLAS_NUM_THREADS"] == "3"
    with pytest.raises(TypeError, match="expected str names and values"):
        with worker_environment({"OPENBLAS_NUM_THREADS": 1}):
            pass


def _environ_writes(path: pathlib.Path) -> list[str]:
    """``os.environ[...] = ...``, ``del os.environ[...]``, ``os.environ.<mutator>(...)`` and
    ``os.putenv``/``os.unsetenv`` in a module."""
    found, text = [], path.read_text()
    if "environ" not in text and "putenv" not in text and "unsetenv" not in text:
        return found
    for node in ast.walk(ast.parse(text)):
        environ = None
        if isinstance(node, (ast.Assign, ast.AugAssign, ast.Delete)):
            for target in node.targets if not isinstance(node, ast.AugAssign) else [node.target]:
                if isinstance(target, ast.Subscript):
                    environ = target.value
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            if node.func.attr in ("setdefault", "update", "pop", "popitem", "clear", "__setitem__"):
                environ = node.func.value
            elif node.func.attr in ("putenv", "unsetenv"):
                found.append(f"{path.name}:{node.lineno}")
        if isinstance(environ, ast.Attribute) and environ.attr == "environ":
            found.append(f"{path.name}:{node.lineno}")
    return found


def test_library_modules_write_no_environment_variables():
    """The plant, the controllers, scores and training leave ``os.environ`` to the program
    (``cheetah3_gym.app``); ``cheetah3_gym.processes`` is the one place that gives worker
    processes theirs, and gives the caller's back."""
    root = pathlib.Path(cheetah3_gym.__file__).parent
    folders = [root / "plant", REPO / "controllers", REPO / "scores", REPO / "training"]
    modules = [p for f in folders for p in f.glob("*.py")]
    modules += [p for p in root.glob("*.py") if p.name != "processes.py"]
    assert len(modules) > 40
    assert {m: w for m in modules if (w := _environ_writes(m))} == {}
    assert _environ_writes(root / "processes.py")  # the check finds what it looks for
