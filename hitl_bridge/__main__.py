"""``python -m hitl_bridge``: the ``hitl-bridge`` command line (:func:`hitl_bridge.cli.main`)."""

import sys

from hitl_bridge.cli import main

sys.exit(main())
