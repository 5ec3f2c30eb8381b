"""The hooks a fieldsdk plugin implements. One per stage kind, registry style.

A plugin module implements any of these with ``@fieldsdk.hookimpl``; each receives a
``register`` callable and calls it once per stage class it provides::

    @fieldsdk.hookimpl
    def register_initializers(register):
        register(MyInitializer)

Hook names are checked at load time: a misspelt hook is an error, not a silent no-op.
"""

from __future__ import annotations

from typing import Callable

import pluggy

PROJECT = "fieldsdk"
hookspec = pluggy.HookspecMarker(PROJECT)
hookimpl = pluggy.HookimplMarker(PROJECT)

Register = Callable[[type], None]


@hookspec
def register_pose_sources(register: Register) -> None:
    """Register :class:`~fieldsdk.stages.PoseSource` subclasses (readers of observations)."""


@hookspec
def register_calibration_sources(register: Register) -> None:
    """Register :class:`~fieldsdk.stages.CalibrationSource` subclasses (readers of cameras)."""


@hookspec
def register_initializers(register: Register) -> None:
    """Register :class:`~fieldsdk.stages.Initializer` subclasses (geometric root initialisation)."""


@hookspec
def register_refiners(register: Register) -> None:
    """Register :class:`~fieldsdk.stages.Refiner` subclasses (learned or identity refinement)."""


#: hook name -> stage kind it registers
HOOK_KINDS: dict[str, str] = {
    "register_pose_sources": "pose-source",
    "register_calibration_sources": "calibration-source",
    "register_initializers": "initializer",
    "register_refiners": "refiner",
}
