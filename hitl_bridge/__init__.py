"""hitl-bridge: a PX4-compatible HIL/SITL bridge and plant for a dual-system hybrid UAV."""

from importlib.metadata import PackageNotFoundError, version

try:
    __version__ = version("hitl-bridge")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"

__all__ = ["__version__"]
