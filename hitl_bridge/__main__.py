import sys

from hitl_bridge.cli import main

sys.exit(main())
