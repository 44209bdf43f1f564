"""hitl-bridge: a PX4-compatible HIL/SITL bridge and plant for a dual-system hybrid UAV."""

import hashlib
import os
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path

try:
    __version__ = version("hitl-bridge")
except PackageNotFoundError:  # running from a source tree that was not installed
    __version__ = "0.0.0+unknown"


def _numba_cache_dir() -> Path:
    """Where numba keeps this source tree's compiled kernels: a directory keyed by a hash of
    every module of the package. Numba's own cache checks only the file that defines a
    kernel, not the constants it imports (hitl_bridge.model.layout's indices are compiled in):
    a changed layout with unchanged kernel files would reuse stale machine code, and an
    upgrade that leaves old cache files next to the sources likewise. A new tree compiles
    once (about a minute on 2 cores), then loads from here."""
    root = Path(__file__).resolve().parent
    h = hashlib.sha256(__version__.encode())
    for path in sorted(root.rglob("*.py")):
        h.update(path.relative_to(root).as_posix().encode())
        h.update(path.read_bytes())
    base = Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache")
    return base / "hitl-bridge" / f"numba-{h.hexdigest()[:16]}"


#: a cache directory of another source tree unused this long is removed (each is ~5 MB)
_STALE_CACHE_S = 14 * 86400


def _prune(current: Path) -> None:
    import shutil
    import time

    for old in current.parent.glob("numba-*"):
        try:
            if old != current and time.time() - old.stat().st_mtime > _STALE_CACHE_S:
                shutil.rmtree(old, ignore_errors=True)
        except OSError:
            pass


if "NUMBA_CACHE_DIR" not in os.environ:  # an explicit setting wins
    try:
        _dir = _numba_cache_dir()
        if not _dir.is_dir():
            _dir.mkdir(parents=True, exist_ok=True)
            _prune(_dir)
        else:
            os.utime(_dir)  # in use: not stale
        os.environ["NUMBA_CACHE_DIR"] = str(_dir)
    except OSError:  # a read-only home: numba's default (next to the sources) then
        pass

__all__ = ["__version__"]
