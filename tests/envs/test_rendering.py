"""The offscreen GL backend is chosen in one place: ``MUJOCO_GL`` kept when set, else EGL,
written with ``setdefault`` semantics; no other module of the envs writes ``os.environ``."""

import ast
import os
import pathlib

import pytest

import cheetah3_gym.envs as envs
from cheetah3_gym.envs.rendering import select_gl_backend


@pytest.mark.parametrize("given, chosen", [(None, "egl"), ("", "egl"), ("  ", "egl"), ("OSMesa", "osmesa")])
def test_the_gl_backend_is_the_users_choice_else_egl(monkeypatch, given, chosen):
    if given is None:
        monkeypatch.delenv("MUJOCO_GL", raising=False)
    else:
        monkeypatch.setenv("MUJOCO_GL", given)
    assert select_gl_backend() == chosen
    assert os.environ["MUJOCO_GL"] == (given if given and given.strip() else "egl")


def _environ_writes(tree: ast.AST) -> list[ast.AST]:
    """Assignments to, deletions from and mutating calls on ``os.environ``."""
    found = []
    for node in ast.walk(tree):
        targets = []
        if isinstance(node, (ast.Assign, ast.Delete)):
            targets = [t.value for t in node.targets if isinstance(t, ast.Subscript)]
        elif isinstance(node, ast.AugAssign) and isinstance(node.target, ast.Subscript):
            targets = [node.target.value]
        elif isinstance(node, ast.Call) and isinstance(node.func, ast.Attribute):
            if node.func.attr in ("setdefault", "update", "pop", "popitem", "clear", "__setitem__"):
                targets = [node.func.value]
            elif node.func.attr in ("putenv", "unsetenv"):
                found.append(node)
        found += [node for t in targets if isinstance(t, ast.Attribute) and t.attr == "environ"]
    return found


def test_only_select_gl_backend_writes_the_environment():
    writers = []
    for path in sorted(pathlib.Path(envs.__file__).parent.glob("*.py")):
        tree = ast.parse(path.read_text())
        functions = [f for f in ast.walk(tree) if isinstance(f, ast.FunctionDef)]
        for node in _environ_writes(tree):
            owners = [f.name for f in functions if any(n is node for n in ast.walk(f))]
            writers.append(f"{path.name}:{owners[-1] if owners else '<module>'}")
    assert writers == ["rendering.py:select_gl_backend"]
