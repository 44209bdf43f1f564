"""The ``hitl-bridge`` command line (the entry point ``hitl_bridge.cli:main``)."""

from hitl_bridge.cli.main import main

__all__ = ["main"]
