import os
import sys

import pytest

# Bytecode is cached even where PYTHONDONTWRITEBYTECODE is set (this host sets it): without
# the cache every test process, and every process a test starts, compiles the package's
# modules and pytest rewrites the asserts of every test module again (about 5 CPU-s a
# process here; the caches are __pycache__ folders, which git ignores). Set before any test
# module is collected: pytest's assertion rewriter reads the flag as it imports each one.
sys.dont_write_bytecode = False
os.environ.pop("PYTHONDONTWRITEBYTECODE", None)

# One thread per numerical library in every test process (and the processes they start):
# the test processes share the cores, and torch's thread pool on the tests' small networks
# spins more than it computes (tests/training/test_residual_sac.py: 7 CPU-s with one
# thread, 14-18 with two on two cores). The trainer itself runs torch on one thread.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


#: The nodeid of the last collected test that uses ``ray_local``: after it, Ray stops.
_LAST_RAY_USER = pytest.StashKey[str]()


def _stop_ray() -> None:
    import sys

    ray = sys.modules.get("ray")
    if ray is not None and ray.is_initialized():
        ray.shutdown()


@pytest.fixture
def ray_local():
    """One local Ray instance (2 CPUs, no dashboard, nothing listening beyond this machine)
    for every test that needs one, started by the first and stopped after the last of them
    in this test process (its daemons take about 7 % of a core while it runs; a test that
    came after the stop would start it again). The tests that use it are in the ``ray``
    xdist group, so that they share one test process and one start (about 10 s here)."""
    ray = pytest.importorskip("ray")
    if not ray.is_initialized():
        ray.init(
            num_cpus=2,
            include_dashboard=False,
            log_to_driver=False,
            runtime_env={"env_vars": {"PYTHONPATH": _ROOT, "OPENBLAS_NUM_THREADS": "1"}},
        )
    return ray


@pytest.hookimpl(tryfirst=True)  # before pytest-xdist's hook reads the groups into the node ids
def pytest_collection_modifyitems(config, items):
    """Every test of a module that uses one of the module's own module-scoped fixtures runs
    in one test process (an xdist group named after the module): split over the two
    processes, --dist loadgroup would build the fixture in each (a closed-loop reference
    run, a multi-task env: 0.5-1 CPU-s each). Tests already in a group keep theirs."""
    for item in items:
        if item.get_closest_marker("xdist_group") is not None:
            continue
        module = item.nodeid.split("::")[0]
        defs = getattr(getattr(item, "_fixtureinfo", None), "name2fixturedefs", {})
        if any(d and d[-1].scope == "module" and d[-1].baseid == module for d in defs.values()):
            item.add_marker(pytest.mark.xdist_group(module))


def pytest_collection_finish(session):
    users = [item.nodeid for item in session.items if "ray_local" in getattr(item, "fixturenames", ())]
    if users:
        session.config.stash[_LAST_RAY_USER] = users[-1]


def pytest_runtest_teardown(item, nextitem):
    if item.nodeid == item.config.stash.get(_LAST_RAY_USER, None):
        _stop_ray()


def pytest_sessionfinish(session):
    _stop_ray()
