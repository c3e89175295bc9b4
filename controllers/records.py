"""Parameter records: the (1,) NumPy structured arrays that the compiled steps read by
field name (``prm[0].name`` inside a kernel), built from a configuration object."""

from __future__ import annotations

import numpy as np


def param_record(dtype: np.dtype, config: object) -> np.ndarray:
    """The (1,) record of ``dtype`` whose every field is the attribute of that name of
    ``config`` (a missing attribute raises ``AttributeError`` naming it)."""
    prm = np.zeros(1, dtype=dtype)
    for name in dtype.names:
        prm[0][name] = getattr(config, name)
    return prm
