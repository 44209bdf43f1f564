"""A campaign's results as they arrive, keyed so that a rerun skips what is done.

A run is identified by its **key**: the hash of its resolved scenario (the scenario with the
controller and the seed left out, the link it flies over, and the bytes of the vehicle, sim
and autopilot files it references), the controller (its name and the hash of its file) and
the seed. Change a gain in a referenced file and the key changes: the run is flown again.

``results.jsonl`` in the campaign directory holds one JSON object per line,
``{"key", "scenario_hash", "controller", "seed", "link", "result"}``, appended and flushed
to the OS as each result arrives (the campaign's process writes it; workers only return
results). Policies:

* **Exactly once.** :meth:`ResultStore.add` ignores a key it already holds, so a run the
  scheduler executed twice (its worker died after finishing, before reporting) is stored
  once. (``replace=True`` appends a new result for the key, which wins on load: ``reproduce``
  flies a stored run again when its run directory, which its figures need, is gone.)
* **A killed campaign loses at most the runs in flight**: every result it received is on
  disk. A kill mid-write leaves at most one torn last line, which :meth:`load` skips (and
  the next append starts on a new line).
* Failed runs are not stored: a rerun tries them again.
"""

from __future__ import annotations

import hashlib
import json
import os
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from hitl_bridge.core.paths import controller_config, resolve_config
from hitl_bridge.experiments.scenario import Scenario

RESULTS_NAME = "results.jsonl"


def _file_sha(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def scenario_hash(sc: Scenario, link: str) -> str:
    """The hash (16 hex digits) of a scenario as resolved, without controller and seed."""
    from hitl_bridge.experiments.runfiles import jsonable

    body = jsonable(replace(sc, controller="", seed=0))
    files = {k: _file_sha(resolve_config(getattr(sc, k)))
             for k in ("vehicle", "sim", "autopilot")}
    text = json.dumps({"scenario": body, "files": files, "link": link}, sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


def controller_id(name: str) -> str:
    """``name#<8 hex digits of its file's hash>``."""
    return f"{name}#{_file_sha(controller_config(name))[:8]}"


@dataclass(frozen=True)
class RunKey:
    scenario_hash: str
    controller: str
    controller_id: str
    seed: int

    @property
    def key(self) -> str:
        return f"{self.scenario_hash}/{self.controller_id}/{self.seed}"


class ResultStore:
    """``results.jsonl`` of a campaign directory (module doc)."""

    def __init__(self, out: Path) -> None:
        self.path = Path(out) / RESULTS_NAME
        self.results: dict[str, dict[str, Any]] = {}
        self.torn_lines = 0
        self.load()
        self._fh: Any = None

    def load(self) -> None:
        if not self.path.exists():
            return
        with self.path.open() as fh:
            for line in fh:
                try:
                    rec = json.loads(line)
                    key = rec["key"]
                except (ValueError, KeyError, TypeError):
                    self.torn_lines += 1  # a kill mid-write: that run is flown again
                    continue
                # a key twice is a replaced result (``add(..., replace=True)``): the last
                self.results[key] = rec

    def __contains__(self, key: str) -> bool:
        return key in self.results

    def get(self, key: str) -> dict[str, Any]:
        return dict(self.results[key]["result"])

    def add(self, rk: RunKey, link: str, result: dict[str, Any], *,
            replace: bool = False) -> bool:
        """Store a result (flushed to the OS before returning); False if the key was there
        (unless ``replace``: a run flown again because what it wrote besides is gone)."""
        if rk.key in self.results and not replace:
            return False
        from hitl_bridge.experiments.runfiles import jsonable

        rec = {"key": rk.key, "scenario_hash": rk.scenario_hash, "controller": rk.controller,
               "controller_id": rk.controller_id, "seed": rk.seed, "link": link,
               "result": jsonable(result)}
        if self._fh is None:
            # a torn last line from a killed writer: start on a line of our own
            torn = self.path.exists() and self.path.stat().st_size > 0 and \
                not self.path.read_bytes()[-1:] == b"\n"
            self._fh = self.path.open("a")
            if torn:
                self._fh.write("\n")
        line = json.dumps(rec) + "\n"
        try:
            self._fh.write(line)
            self._fh.flush()
        except OSError:
            # the disk is full: what did not reach it must not pass for stored; the next
            # load skips a torn line
            self._fh = None
            raise
        self.results[rk.key] = rec
        return True

    def close(self) -> None:
        if self._fh is not None:
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self._fh.close()
            self._fh = None
