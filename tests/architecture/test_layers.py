"""The layer contract (pyproject.toml [tool.importlinter]) holds, and it sees what it must:
function-level imports, indirect imports of MuJoCo and Gymnasium, cycles. CI runs the same
check (``python .ci/lint_imports.py``)."""

import importlib.util
import pathlib
import subprocess
import sys
import textwrap

REPO = pathlib.Path(__file__).resolve().parents[2]


def _lint_module():
    spec = importlib.util.spec_from_file_location("lint_imports", REPO / ".ci" / "lint_imports.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


lint_imports = _lint_module()


def test_the_installed_tree_is_the_wheels_layout(tmp_path):
    """Every package of [tool.setuptools] lands under cheetah3_gym/, from its own folder, and
    every sub-package is listed."""
    assert lint_imports.link_installed_tree(REPO, tmp_path) == ["cheetah3_gym"]
    assert [p.name for p in tmp_path.iterdir()] == ["cheetah3_gym"]
    for package, folder in lint_imports.package_folders(REPO).items():
        init = tmp_path.joinpath(*package.split("."), "__init__.py")
        assert init.resolve() == (folder / "__init__.py").resolve(), package
    listed = {folder.resolve() for folder in lint_imports.package_folders(REPO).values()}
    for folder in list(listed):  # a sub-package left out of the list would be left out of the wheel
        for sub in folder.iterdir():
            assert not (sub / "__init__.py").is_file() or sub.resolve() in listed, f"{sub} is not in packages"
    locomotion = tmp_path / "cheetah3_gym/controllers/locomotion.py"
    assert locomotion.resolve() == REPO / "controllers/locomotion.py"


def test_the_import_contracts_are_kept():
    result = lint_imports.lint()
    assert result.returncode == 0, result.stdout + result.stderr
    assert "0 broken" in result.stdout


def test_the_contracts_catch_function_level_imports_indirect_imports_and_cycles(tmp_path):
    """Probe modules added to a copy of the tree break each contract: plant functions
    importing the controllers and Gymnasium, a controllers function reaching MuJoCo through the plant's
    simulator, scores importing training, and two plant modules importing each other."""
    lint_imports.link_installed_tree(REPO, tmp_path)
    probes = {
        "plant/probe_up.py": "def f():\n    from cheetah3_gym.controllers import locomotion\n",
        "plant/probe_gym.py": "def f():\n    import gymnasium.spaces\n",
        "controllers/probe_sim.py": "def f():\n    import cheetah3_gym.plant.simulator\n",
        "scores/probe_training.py": "def f():\n    import cheetah3_gym.training.config\n",
        "plant/probe_a.py": "def f():\n    from cheetah3_gym.plant import probe_b\n",
        "plant/probe_b.py": "from cheetah3_gym.plant import probe_a\n",
    }
    for name, text in probes.items():
        (tmp_path / "cheetah3_gym" / name).write_text(textwrap.dedent(text))
    result = lint_imports.lint(REPO, tmp_path)
    out = result.stdout
    assert result.returncode == 1, out
    assert "cheetah3_gym.plant.probe_up -> cheetah3_gym.controllers.locomotion" in out
    assert "cheetah3_gym.plant.probe_gym -> gymnasium" in out
    assert "cheetah3_gym.controllers.probe_sim -> cheetah3_gym.plant.simulator" in out  # on to mujoco
    assert "cheetah3_gym.scores.probe_training -> cheetah3_gym.training.config" in out
    assert "No cycles are allowed in cheetah3_gym.plant" in out
    assert "Contracts: 0 kept, 4 broken." in out


def test_importing_the_controllers_loads_no_simulator():
    """Importing every module of the controllers loads neither MuJoCo nor the envs, nor
    Pinocchio: the contract lets the leg dynamics import Pinocchio inside a function, run
    when they are first built, not at import. (Gymnasium's registry comes with ``import
    cheetah3_gym``.)"""
    code = (
        "import sys, importlib, pkgutil, cheetah3_gym.controllers as c\n"
        "for m in pkgutil.iter_modules(c.__path__):\n"
        "    importlib.import_module('cheetah3_gym.controllers.' + m.name)\n"
        "assert 'cheetah3_gym.controllers.locomotion' in sys.modules\n"
        "print(','.join(n for n in ('mujoco', 'pinocchio', 'cheetah3_gym.envs') if n in sys.modules))\n"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
