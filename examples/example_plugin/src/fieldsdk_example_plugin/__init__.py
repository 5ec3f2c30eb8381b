"""fieldsdk-example-plugin: registers the ``median-foot`` initializer with fieldsdk.

This module is what the ``fieldsdk`` entry point names; fieldsdk imports it and calls its
hook implementations.
"""

from __future__ import annotations

from fieldsdk import hookimpl

from .median_foot import MedianFoot, MedianFootConfig, median_foot

__version__ = "0.1.0"


@hookimpl
def register_initializers(register):
    register(MedianFoot)


__all__ = ["MedianFoot", "MedianFootConfig", "median_foot", "register_initializers"]
