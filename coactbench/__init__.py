"""coactbench: a test bench and characterization suite for co-actuation haptic devices."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("coactbench")
except PackageNotFoundError:  # running from a source tree that was never installed
    __version__ = "0.0.0+unknown"
