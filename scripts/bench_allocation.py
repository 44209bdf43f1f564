"""Print the allocator benchmark's figures (same as ``hitl-bridge bench --only allocator``)."""

from __future__ import annotations

import json

from hitl_bridge.bench.allocation import run

if __name__ == "__main__":
    print(json.dumps(run(), sort_keys=True))
