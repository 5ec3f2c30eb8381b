"""Array fields inside pydantic models: conversion, shape checks and the first bad entry's place."""

from __future__ import annotations

from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict

from fieldsdk.core.errors import InputError


def first_bad(mask: np.ndarray) -> tuple[int, ...]:
    """Index tuple of the first True entry of ``mask``."""
    return tuple(int(i) for i in np.argwhere(mask)[0])


def as_array(value: Any, field: str, dtype=np.float64) -> np.ndarray:
    """``value`` as a real float array; anything else (text, complex, ragged) is an InputError."""
    kind = getattr(value, "dtype", None)
    if kind is not None and np.dtype(kind).kind == "c":
        raise InputError(f"expected real numbers, got dtype {kind}", field=field)
    try:
        return np.asarray(value, dtype=dtype)
    except (TypeError, ValueError, OverflowError) as exc:
        raise InputError(f"expected a numeric array ({exc})", field=field) from None


def check_shape(arr: np.ndarray, field: str, shape: tuple, names: str) -> None:
    """``shape`` holds ints or None (any size); ``names`` spells the expectation, e.g. '(T, 3, 3)'."""
    if arr.ndim != len(shape) or any(s is not None and s != a for s, a in zip(shape, arr.shape)):
        raise InputError(f"expected shape {names}, got {tuple(arr.shape)}", field=field)


class ArrayModel(BaseModel):
    model_config = ConfigDict(arbitrary_types_allowed=True, extra="forbid", validate_assignment=False)
