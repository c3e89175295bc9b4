import os

import pytest

# One thread per numerical library in every test process (and the processes they start):
# the test processes share the cores, and torch's thread pool on the tests' small networks
# spins more than it computes (tests/training/test_residual_sac.py: 7 CPU-s with one
# thread, 14-18 with two on two cores). The trainer itself runs torch on one thread.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")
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
