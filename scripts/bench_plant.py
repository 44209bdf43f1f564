"""Print the plant benchmark's figures (same as ``hitl-bridge bench --only plant``)."""

from __future__ import annotations

import json

from hitl_bridge.bench.plant import run

if __name__ == "__main__":
    print(json.dumps(run(), sort_keys=True))
