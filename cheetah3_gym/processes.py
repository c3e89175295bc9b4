"""The environment of worker processes (``scores.evaluate``'s episode pool, ``training``'s
``SubprocVecEnv``), given to them without changing the caller's.

OpenBLAS, numpy's BLAS, sizes its thread pool from ``OPENBLAS_NUM_THREADS`` when numpy is
loaded. A spawned worker loads numpy before any initializer of its pool runs (unpickling the
job imports the package), so the variable must be in the worker's environment when it
starts, and ``multiprocessing`` starts workers with the parent's ``os.environ``: it takes no
environment of its own. :func:`worker_environment` therefore sets the variables for the
start of the workers only and gives the caller's values back when the block ends. Like
``cheetah3_gym.errors``, this module sits outside the layers (standard library only).
"""

from __future__ import annotations

import contextlib
import os
from collections.abc import Iterator, Mapping

#: One BLAS thread per worker: N workers on N cores, not N x N threads.
WORKER_ENVIRONMENT: Mapping[str, str] = {"OPENBLAS_NUM_THREADS": "1"}


@contextlib.contextmanager
def worker_environment(variables: Mapping[str, str] = WORKER_ENVIRONMENT) -> Iterator[dict[str, str]]:
    """Processes started inside the block get ``variables`` in their environment, except
    those that the caller has set (its own choice wins); on leaving, ``os.environ`` is as it
    was. Yields the variables that the workers get. Start the workers inside the block (a
    ``ProcessPoolExecutor`` starts them at ``submit``), and wait for them outside it."""
    for name, value in variables.items():
        if not isinstance(name, str) or not isinstance(value, str):
            raise TypeError(f"worker environment {name!r}={value!r}: expected str names and values")
    added = {name: value for name, value in variables.items() if name not in os.environ}
    os.environ.update(added)
    try:
        yield {name: os.environ[name] for name in variables}
    finally:
        for name in added:
            os.environ.pop(name, None)
