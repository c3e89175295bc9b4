import os

import pytest

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("MUJOCO_GL", "egl")

_ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.fixture(scope="session")
def ray_local():
    """One local Ray instance (2 CPUs, no dashboard, nothing listening beyond this machine)
    for every test that needs one, shut down at the end of the session. The tests that use
    it are in the ``ray`` xdist group, so that they share one test process and one start
    (about 20 s here)."""
    ray = pytest.importorskip("ray")
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        runtime_env={"env_vars": {"PYTHONPATH": _ROOT, "OPENBLAS_NUM_THREADS": "1"}},
    )
    try:
        yield ray
    finally:
        ray.shutdown()
