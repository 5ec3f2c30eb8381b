"""Optional heavy dependencies of the exports, imported on first use with a clear message."""

from __future__ import annotations

import importlib
from types import ModuleType

from fieldsdk.core.errors import FieldsdkError

#: import name -> (pip package, fieldsdk extra that installs it)
PACKAGES: dict[str, tuple[str, str]] = {
    "pandas": ("pandas", "export"),
    "pyarrow": ("pyarrow", "export"),
    "kloppy": ("kloppy", "export"),
    "rerun": ("rerun-sdk", "rerun"),
}


class MissingDependencyError(FieldsdkError):
    """An optional library an export needs is not installed."""


def require(module: str, purpose: str) -> ModuleType:
    """Import ``module`` or raise :class:`MissingDependencyError` naming the pip package and extra."""
    package, extra = PACKAGES.get(module, (module, "export"))
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        missing = getattr(exc, "name", None)
        if missing is not None and missing.split(".")[0] != module.split(".")[0]:
            # the package is there and one of its own imports failed: say that, not "not installed"
            raise MissingDependencyError(
                f"{purpose} needs the optional package '{package}', which is installed but cannot be imported: "
                f"{type(exc).__name__}: {exc} (install what it lacks, or reinstall it: pip install --force-reinstall "
                f"{package})") from None
        raise MissingDependencyError(
            f"{purpose} needs the optional package '{package}', which is not installed; "
            f"install it with: pip install 'fieldsdk[{extra}]' (or pip install {package})") from None
