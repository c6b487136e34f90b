"""coactbench: a test bench and characterization suite for co-actuation haptic devices."""

from __future__ import annotations


def __getattr__(name: str) -> str:
    # The version is looked up when first asked for, not when the package is imported: importlib.metadata
    # imports email and socket, and the console script (entry.py) imports this package before its Ctrl-C
    # guard can be in place.
    if name == "__version__":
        from importlib.metadata import PackageNotFoundError, version

        try:
            value = version("coactbench")
        except PackageNotFoundError:  # running from a source tree that was never installed
            value = "0.0.0+unknown"
        globals()["__version__"] = value
        return value
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
