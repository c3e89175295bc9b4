"""Checks the import contracts of ``pyproject.toml`` ([tool.importlinter]) on the installed layout.

import-linter's graph (grimp) finds a package's modules by walking its folder. The folders
``controllers/``, ``envs/``, ``scores/`` and ``training/`` sit at the top of the repository and
install as ``cheetah3_gym.controllers``, ... through setuptools' ``package-dir``, which an
editable install maps only at import time, so grimp would not see them under ``cheetah3_gym``.
This script links every module of the packages that ``[tool.setuptools]`` lists into a
temporary tree of the installed layout (the wheel's), and runs ``lint-imports`` over it.

    python .ci/lint_imports.py            # exit 0 when every contract is kept

``link_installed_tree(repo, dest)`` builds the tree (tests/architecture uses it).
"""

from __future__ import annotations

import os
import pathlib
import subprocess
import sys
import tempfile
import tomllib

REPO = pathlib.Path(__file__).resolve().parent.parent


def package_folders(repo: pathlib.Path) -> dict[str, pathlib.Path]:
    """Installed package name -> its folder in ``repo``, as setuptools maps it (``packages``
    of ``[tool.setuptools]``; the longest ``package-dir`` prefix, else the dotted path)."""
    tool = tomllib.loads((repo / "pyproject.toml").read_text())["tool"]["setuptools"]
    mapping: dict[str, str] = tool.get("package-dir", {})
    folders = {}
    for package in tool["packages"]:
        parts = package.split(".")
        for n in range(len(parts), 0, -1):
            prefix = ".".join(parts[:n])
            if prefix in mapping:
                folders[package] = repo / mapping[prefix] / pathlib.Path(*parts[n:])
                break
        else:
            folders[package] = repo / pathlib.Path(*parts)
    return folders


def link_installed_tree(repo: pathlib.Path, dest: pathlib.Path) -> list[str]:
    """Symlink each ``*.py`` file of every listed package to ``dest/<package path>/``, as a
    wheel would lay them out; returns the root package names (top-level, sorted)."""
    for package, folder in package_folders(repo).items():
        if not (folder / "__init__.py").is_file():
            raise FileNotFoundError(f"package {package!r} maps to {folder}, which has no __init__.py")
        target = dest.joinpath(*package.split("."))
        target.mkdir(parents=True, exist_ok=True)
        for module in sorted(folder.glob("*.py")):
            (target / module.name).symlink_to(module)
    return sorted({package.split(".")[0] for package in package_folders(repo)})


def lint(repo: pathlib.Path = REPO, tree: pathlib.Path | None = None) -> subprocess.CompletedProcess:
    """Run ``lint-imports`` with ``repo``'s contracts over ``tree`` (a fresh link tree of
    ``repo`` when None); its output is captured."""
    with tempfile.TemporaryDirectory(prefix="cheetah3-layers-") as scratch:
        if tree is None:
            tree = pathlib.Path(scratch)
            link_installed_tree(repo, tree)
        # lint-imports puts its working directory first on sys.path: the tree's packages are
        # found before the editable install's.
        env = dict(os.environ, PYTHONPATH=str(tree))
        command = ["lint-imports", str(repo / "pyproject.toml"), "--no-cache"]
        return subprocess.run(command, cwd=tree, env=env, capture_output=True, text=True)


def main() -> int:
    result = lint()
    sys.stdout.write(result.stdout)
    sys.stderr.write(result.stderr)
    return result.returncode


if __name__ == "__main__":
    sys.exit(main())
