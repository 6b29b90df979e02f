"""Accept numpy arrays, torch tensors and nested lists; hand numpy to everything below."""

from __future__ import annotations

from typing import Any

import numpy as np


def to_numpy(value: Any, dtype: Any = np.float32) -> np.ndarray:
    if hasattr(value, "detach") and hasattr(value, "cpu"):  # a torch tensor, without importing torch
        value = value.detach().cpu().numpy()
    return np.asarray(value, dtype=dtype)


def to_numpy_or_none(value: Any, dtype: Any = np.float32) -> np.ndarray | None:
    return None if value is None else to_numpy(value, dtype)
