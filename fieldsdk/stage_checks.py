"""What a stage hands on is checked before the next stage sees it, and a third-party stage that
fails is named.

The pipeline trusts no stage's output: an initializer, refiner or smoother (built-in or a
plugin) must return a :class:`~fieldsdk.stages.RootEstimate` whose ``root_cam`` is a float
``(T, N, 3)`` numpy array and whose ``code`` is an integer ``(T, N)`` array of known
:class:`~fieldsdk.core.validity.Invalid` reasons. Anything else is a one-line
:class:`~fieldsdk.core.errors.PluginError` naming the stage, its package and what was expected,
instead of an error from deep inside the next stage (or a code that breaks the summary later).
An exception raised inside a third-party stage becomes a ``PluginError`` naming the plugin (the
original is chained as its cause); the built-in stages' own exceptions pass unchanged.
"""

from __future__ import annotations

from contextlib import contextmanager
from typing import Any, Iterator

import numpy as np

from fieldsdk.core.errors import FieldsdkError, PluginError
from fieldsdk.core.validity import Invalid, combine
from fieldsdk.registry import get_registry
from fieldsdk.stages import RootEstimate

__all__ = ["checked_estimate", "checked_smoothing", "stage_calls", "stage_label"]

#: the package the built-in stages are registered from
BUILTIN_PACKAGE = "fieldsdk"
_KNOWN = np.zeros(256, bool)
_KNOWN[[int(c) for c in Invalid]] = True


def _info(stage: Any):
    info = get_registry().stages.get((stage.kind, stage.name))
    return info if info is not None and info.cls is type(stage) else None


def stage_label(stage: Any) -> str:
    """``initializer 'x' (package p)``: how errors name a stage (the package where not built in)."""
    info = _info(stage)
    package = f" (package {info.package})" if info is not None and info.package != BUILTIN_PACKAGE else ""
    return f"{stage.kind} '{stage.name}'{package}"


def _builtin(stage: Any) -> bool:
    info = _info(stage)
    return info is not None and info.package == BUILTIN_PACKAGE


@contextmanager
def stage_calls(stage: Any, what: str) -> Iterator[None]:
    """Inside the block, an exception of a third-party ``stage`` (not a fieldsdk error) becomes a
    :class:`PluginError` naming it and ``what`` it was doing (e.g. ``on sequence 'x'``)."""
    try:
        yield
    except FieldsdkError:
        raise
    except Exception as exc:
        if _builtin(stage):
            raise
        detail = str(exc) or "(no message)"
        raise PluginError(f"{stage_label(stage)} failed {what}: {type(exc).__name__}: {detail}") from exc


def checked_estimate(stage: Any, shape: tuple[int, int], est: Any) -> RootEstimate:
    """``est`` as returned by ``stage`` for a ``shape = (T, N)`` sequence, checked: a
    :class:`~fieldsdk.stages.RootEstimate` with a float ``root_cam`` ``(T, N, 3)`` and an integer
    ``code`` ``(T, N)`` of known reasons; ``code`` comes back as ``uint8``."""
    label = stage_label(stage)
    if not isinstance(est, RootEstimate):
        raise PluginError(f"{label} returned {_kind_of(est)}; expected a fieldsdk.stages.RootEstimate")
    T, N = shape
    root, code = est.root_cam, est.code
    for name, arr, want, kinds in (("root_cam", root, (T, N, 3), "f"), ("code", code, (T, N), "iu")):
        if not isinstance(arr, np.ndarray):
            raise PluginError(f"{label} returned a {name} that is {_kind_of(arr)}; expected a numpy array "
                              f"of shape {want}")
        if arr.shape != want:
            raise PluginError(f"{label} returned {name} of shape {arr.shape}; expected {want} "
                              f"(T={T} frames, N={N} tracks{', xyz' if len(want) == 3 else ''})")
        if arr.dtype.kind not in kinds:
            expected = "a float array" if kinds == "f" else "an integer array of fieldsdk.Invalid reasons"
            hint = " (a bool mask is no reason: True would read as ABSENT)" if arr.dtype == bool else ""
            raise PluginError(f"{label} returned {name} of dtype {arr.dtype}; expected {expected}{hint}")
    if code.dtype != np.uint8:
        wide = code.astype(np.int64)
        bad = (wide < 0) | (wide > 255)
        if bad.any():
            _unknown_code(label, wide, bad)
        code = wide.astype(np.uint8)
    bad = ~_KNOWN[code]
    if bad.any():
        _unknown_code(label, code, bad)
    if code is est.code:
        return est
    return RootEstimate(root_cam=root, code=code, extras=est.extras)


def checked_smoothing(stage: Any, shape: tuple[int, int], refined_code: np.ndarray, est: Any) -> RootEstimate:
    """A smoother's ``est`` checked (:func:`checked_estimate`), every player-frame the refiner gave no
    answer (``refined_code``, ``(T, N)``) keeping its reason: a smoother may move roots, not revive them."""
    est = checked_estimate(stage, shape, est)
    code = combine(refined_code, est.code)
    if np.array_equal(code, est.code):
        return est
    return RootEstimate(root_cam=est.root_cam, code=code, extras=est.extras)


def _unknown_code(label: str, code: np.ndarray, bad: np.ndarray) -> None:
    f, p = (int(i) for i in np.argwhere(bad)[0])
    known = ", ".join(f"{int(c)} {c.name}" for c in Invalid)
    raise PluginError(f"{label} returned code {int(code[f, p])} at frame {f}, player {p}: not a reason "
                      f"fieldsdk knows ({known}); see fieldsdk.core.validity.Invalid")


def _kind_of(value: Any) -> str:
    if value is None:
        return "None"
    return f"a {type(value).__module__}.{type(value).__qualname__}" \
        if type(value).__module__ not in ("builtins",) else f"a {type(value).__name__}"
