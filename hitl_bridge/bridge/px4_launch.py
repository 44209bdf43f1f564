"""Start and stop PX4 SITL as a child of the bridge (``hitl-bridge sitl --px4 PATH``).

``PATH`` is one of (:func:`find_px4`):

* a PX4 build directory (``build/px4_sitl_default``, or a copy such as ``../shared/px4-sitl``):
  ``bin/px4`` next to ``etc/init.d-posix/rcS``; started as ``px4 -i N -d -w WORKDIR ETC``;
* that ``bin/px4`` itself;
* a launcher script taking the instance as its only argument and honouring
  ``PX4_SITL_WORKDIR`` / ``PX4_SITL_KEEP`` (``run-px4-sitl``); it is recognised by a ``#!``
  line and the word "px4" in its text.

Policies, stated once:

* **Parameters at boot.** PX4's posix ``rcS`` runs ``param set NAME VALUE`` for every
  environment variable ``PX4_PARAM_NAME=VALUE`` after the airframe reset and before the
  airframe's ``param set-default`` lines, so a ``.params`` file passed this way holds from the
  first boot: no MAVLink push, no restart. Names are checked against the build's
  ``etc/extras/parameters.json.xz`` before anything starts (when the build has it) and against
  PX4's "Parameter NAME not found." in its log once it connects (always).
* **Its log.** PX4's stdout and stderr go to one file of the run directory; the last line of it
  is what an error shows when PX4 exits during boot.
* **Its ULog.** ``SDLOG_MODE 2`` (from boot until shutdown, unless the ``.params`` file says
  otherwise) into a working directory of our own; :meth:`Px4Process.collect_ulogs` moves the
  ``.ulg`` files into the run directory after PX4 has exited.
* **Stopping.** PX4 in lockstep can only finish its shutdown while its clock is stepped, so the
  caller keeps stepping the plant while PX4 exits (:meth:`Px4Process.request_stop`, then
  :meth:`Px4Process.poll` from the stepping loop); after ``grace_s`` the process group gets
  SIGKILL. The child has its own process group and is killed by the kernel if the bridge dies
  (PR_SET_PDEATHSIG), so nothing outlives the bridge.
* **Speed.** ``PX4_SIM_SPEED_FACTOR`` is passed to PX4 (its rcS scales the data-link, RC,
  offboard and onboard-computer loss time-outs by it) with the real-time factor the bridge paces
  at; for "as fast as possible" :data:`MAX_SPEED_NOMINAL` (or the user's own value).
"""

from __future__ import annotations

import ctypes
import json
import logging
import lzma
import os
import re
import shutil
import signal
import socket
import subprocess
import time
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import IO

from hitl_bridge.bridge.px4_params import Px4Param
from hitl_bridge.mavlink.param_store import ParamType

log = logging.getLogger(__name__)

#: The time-out scale given to PX4 for ``--speed max`` (lockstep against this plant runs at
#: 5-7x real time on a 2-core machine; 10 leaves margin for faster ones)
MAX_SPEED_NOMINAL = 10.0
#: Simulator TCP port of PX4 instance 0 (px4-rc.simulator: 4560 + instance)
SIM_PORT_BASE = 4560
#: PX4 SITL's environment that selects another simulator than simulator_mavlink
_OTHER_SIMULATOR_ENV = ("PX4_SIMULATOR", "PX4_SIM_HOSTNAME", "PX4_GZ_WORLD", "PX4_GZ_MODEL",
                        "PX4_GZ_MODEL_NAME")
_NOT_FOUND = re.compile(r"Parameter (\S+) not found")
_PR_SET_PDEATHSIG = 1


class Px4LaunchError(Exception):
    """PX4 could not be started or did not boot: one line naming the cause."""


@dataclass(frozen=True)
class Px4Build:
    """How to start PX4: ``launcher`` (a script taking INSTANCE) or ``px4_bin`` + ``etc_dir``.
    ``metadata`` is the build's parameter metadata (``parameters.json.xz``) when found."""

    given: Path
    launcher: Path | None = None
    px4_bin: Path | None = None
    etc_dir: Path | None = None
    metadata: Path | None = None

    def describe(self) -> str:
        return f"launcher {self.launcher}" if self.launcher else f"{self.px4_bin}"


def _is_elf(path: Path) -> bool:
    with path.open("rb") as f:
        return f.read(4) == b"\x7fELF"


def _metadata(etc: Path) -> Path | None:
    p = etc / "extras" / "parameters.json.xz"
    return p if p.is_file() else None


def find_px4(path: str | Path) -> Px4Build:
    """What ``--px4 PATH`` names (module doc). Raises :class:`Px4LaunchError` when it does not
    exist, is not executable, or is not PX4."""
    given = Path(path).expanduser()
    hint = ("expected a PX4 SITL build directory (bin/px4 and etc/init.d-posix/rcS), its "
            "bin/px4, or a launcher script such as run-px4-sitl")
    if not given.exists():
        raise Px4LaunchError(f"--px4 {path}: no such file or directory")
    p = given.resolve()
    if p.is_dir():
        px4, etc = p / "bin" / "px4", p / "etc"
        if px4.is_file() and os.access(px4, os.X_OK) and (etc / "init.d-posix" / "rcS").is_file():
            return Px4Build(given, px4_bin=px4, etc_dir=etc, metadata=_metadata(etc))
        raise Px4LaunchError(f"--px4 {path}: not a PX4 SITL build ({hint})")
    if not os.access(p, os.X_OK):
        raise Px4LaunchError(f"--px4 {path}: not executable ({hint})")
    if _is_elf(p):
        etc = p.parent.parent / "etc"
        if p.name == "px4" and (etc / "init.d-posix" / "rcS").is_file():
            return Px4Build(given, px4_bin=p, etc_dir=etc, metadata=_metadata(etc))
        raise Px4LaunchError(f"--px4 {path}: not PX4 ({hint})")
    with p.open("rb") as f:
        head = f.read(1 << 16)
    if head.startswith(b"#!") and b"px4" in head.lower():
        return Px4Build(given, launcher=p, metadata=_metadata(p.parent / "etc"))
    raise Px4LaunchError(f"--px4 {path}: not PX4 ({hint})")


def free_px4_instance(n: int = 1) -> int | None:
    """The first k (0..9: above 9 PX4 SITL shares one API port) with PX4 instances k..k+n-1
    free here: simulator TCP 4560+i, API UDP 14540+i and 14580+i, GCS UDP 18570+i bindable
    and no PX4 lock file; None if there is none."""
    def bindable(kind: int, port: int) -> bool:
        try:
            with socket.socket(socket.AF_INET, kind) as s:
                s.bind(("127.0.0.1", port))
            return True
        except OSError:
            return False

    for k in range(0, 11 - n):
        if all(bindable(socket.SOCK_STREAM, 4560 + i)
               and all(bindable(socket.SOCK_DGRAM, p) for p in (14540 + i, 14580 + i, 18570 + i))
               and not Path(f"/tmp/px4_lock-{i}").exists() for i in range(k, k + n)):
            return k
    return None


def known_param_names(build: Px4Build) -> frozenset[str] | None:
    """Every parameter name of the build, from its metadata; None when it has none."""
    if build.metadata is None:
        return None
    try:
        data = json.loads(lzma.open(build.metadata).read())
        return frozenset(str(p["name"]) for p in data["parameters"])
    except (OSError, ValueError, KeyError, TypeError, lzma.LZMAError) as exc:
        log.warning("px4: cannot read %s (%s): parameter names checked at boot only",
                    build.metadata, exc)
        return None


def check_param_names(build: Px4Build, params: Sequence[Px4Param], source: str) -> None:
    """Raise :class:`Px4LaunchError` naming the first parameter the build does not know."""
    names = known_param_names(build)
    if names is None:
        return
    for p in params:
        if p.name not in names:
            raise Px4LaunchError(f"{source}: PX4 ({build.describe()}) has no parameter "
                                 f"{p.name}")


def param_env(params: Iterable[Px4Param]) -> dict[str, str]:
    """``PX4_PARAM_<NAME>`` = the value as PX4's ``param set`` parses it."""
    out: dict[str, str] = {}
    for p in params:
        out[f"PX4_PARAM_{p.name}"] = (str(int(p.value)) if p.type is ParamType.INT32
                                      else repr(float(p.value)))
    return out


def speed_env(speed_factor: float | None, environ: Mapping[str, str]) -> str:
    """PX4_SIM_SPEED_FACTOR for PX4: the pacing factor, or for None (as fast as possible) the
    user's own value if set, else :data:`MAX_SPEED_NOMINAL`."""
    if speed_factor is not None:
        return f"{speed_factor:g}"
    return environ.get("PX4_SIM_SPEED_FACTOR") or f"{MAX_SPEED_NOMINAL:g}"


def _die_with_parent(sig: int) -> None:
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(_PR_SET_PDEATHSIG, sig)


class Px4Process:
    """One PX4 instance: started by :meth:`start`, stopped by :meth:`request_stop` (while the
    caller keeps stepping its clock) and :meth:`poll`, or at once by :meth:`kill`.

    ``workdir`` is PX4's working directory (parameters, dataman, ``log/``); it is created fresh.
    ``env`` adds to (and overrides) the bridge's environment. ``log_path`` receives PX4's stdout
    and stderr.
    """

    def __init__(self, build: Px4Build, instance: int, *, env: Mapping[str, str],
                 log_path: Path, workdir: Path, grace_s: float = 8.0) -> None:
        self.build = build
        self.instance = instance
        self.env = dict(env)
        self.log_path = log_path
        self.workdir = workdir
        self.grace_s = grace_s
        self.proc: subprocess.Popen[bytes] | None = None
        self._log: IO[bytes] | None = None
        self._kill_at: float | None = None
        self.killed = False
        self.starts = 0

    # ------------------------------------------------------------------ start
    def _command(self) -> list[str]:
        b = self.build
        if b.launcher is not None:
            return [str(b.launcher), str(self.instance)]
        assert b.px4_bin is not None and b.etc_dir is not None
        px4 = b.px4_bin
        if not os.access(px4.parent / "px4-param", os.X_OK):
            # rcS runs PX4's commands as px4-<name> links next to the binary; a copied build
            # may have lost them (run-px4-sitl does the same)
            links = self.workdir / ".bin"
            links.mkdir(parents=True, exist_ok=True)
            names = px4.parent / "commands.txt"
            if not names.is_file():
                raise Px4LaunchError(f"{px4}: no px4-<command> links next to it and no "
                                     "commands.txt to make them from")
            (links / "px4").unlink(missing_ok=True)
            (links / "px4").symlink_to(px4)
            alias = px4.parent / "px4-alias.sh"
            if alias.is_file():
                shutil.copy(alias, links / "px4-alias.sh")
            for name in names.read_text().split():
                link = links / f"px4-{name}"
                link.unlink(missing_ok=True)
                link.symlink_to(px4)
            px4 = links / "px4"
        return [str(px4), "-i", str(self.instance), "-d", "-w", str(self.workdir),
                str(b.etc_dir)]

    def start(self) -> None:
        """Start PX4 (again, after it exited: its working directory is kept, so are its
        parameters and earlier ULogs). Raises :class:`Px4LaunchError` if the OS refuses."""
        if self.proc is not None and self.proc.poll() is None:
            raise RuntimeError("PX4 is already running")
        self.workdir.mkdir(parents=True, exist_ok=True)
        env = dict(os.environ)
        for k in _OTHER_SIMULATOR_ENV:
            env.pop(k, None)
        env.setdefault("PX4_SYS_AUTOSTART", "1040")
        env.setdefault("PX4_SIM_MODEL", "gazebo-classic_standard_vtol")
        env.update(self.env)
        env["PX4_SITL_WORKDIR"] = str(self.workdir)
        env["PX4_SITL_KEEP"] = "1"  # the launcher must not wipe our ULogs between starts
        env["PX4_SITL_STOP_GRACE"] = f"{max(1.0, self.grace_s - 2.0):g}"
        cmd = self._command()
        self._log = self.log_path.open("ab")
        self._log.write(f"hitl-bridge: starting PX4: {' '.join(cmd)}\n".encode())
        self._log.flush()
        # a launcher gets SIGTERM (it stops PX4 itself, with its grace); px4 SIGKILL
        sig = signal.SIGTERM if self.build.launcher is not None else signal.SIGKILL
        try:
            self.proc = subprocess.Popen(
                cmd, cwd=self.workdir, env=env, stdin=subprocess.DEVNULL, stdout=self._log,
                stderr=subprocess.STDOUT, start_new_session=True,
                preexec_fn=lambda: _die_with_parent(sig))
        except OSError as exc:
            self._log.close()
            raise Px4LaunchError(f"--px4 {self.build.given}: cannot start: {exc}") from None
        self._kill_at = None
        self.killed = False
        self.starts += 1
        log.info("px4 instance %d: started %s (pid %d), log %s", self.instance,
                 self.build.describe(), self.proc.pid, self.log_path)

    # ------------------------------------------------------------------ state
    @property
    def pid(self) -> int | None:
        return None if self.proc is None else self.proc.pid

    def poll(self) -> int | None:
        """The exit code once PX4 has exited (and its group is cleaned up), else None; past the
        stop grace the process group is killed here."""
        if self.proc is None:
            return None
        rc = self.proc.poll()
        if rc is None and self._kill_at is not None and time.monotonic() >= self._kill_at:
            log.warning("px4 instance %d: still running %.0f s after SIGTERM: SIGKILL",
                        self.instance, self.grace_s)
            self.kill()
            rc = self.proc.poll()
        if rc is not None:
            self._reap()
        return rc

    @property
    def running(self) -> bool:
        return self.proc is not None and self.poll() is None

    def log_lines(self) -> list[str]:
        try:
            return self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return []

    def last_line(self, n: int = 1) -> str:
        """The last ``n`` non-empty lines PX4 printed, joined by " / " (the bridge's own line
        about the start excluded)."""
        got: list[str] = []
        for ln in reversed(self.log_lines()):
            ln = re.sub(r"\x1b\[[0-9;]*m", "", ln).strip()
            if ln and not ln.startswith("hitl-bridge:"):
                got.append(ln)
                if len(got) == n:
                    break
        return " / ".join(reversed(got)) or "(no output)"

    def unknown_params(self, names: Iterable[str]) -> list[str]:
        """The names among ``names`` that PX4's log reports "Parameter NAME not found"."""
        wanted = set(names)
        return [m.group(1) for ln in self.log_lines() if (m := _NOT_FOUND.search(ln))
                and m.group(1) in wanted]

    # ------------------------------------------------------------------ stop
    def request_stop(self) -> None:
        """SIGTERM PX4 (a launcher forwards it); :meth:`poll` kills the group after
        ``grace_s``. The caller must keep stepping PX4's clock meanwhile."""
        if self.proc is None or self.proc.poll() is not None or self._kill_at is not None:
            return
        try:
            self.proc.send_signal(signal.SIGTERM)
        except OSError:
            pass
        self._kill_at = time.monotonic() + self.grace_s

    def kill(self) -> None:
        """SIGKILL PX4's process group now (idempotent)."""
        if self.proc is None:
            return
        if self.proc.poll() is None:
            self.killed = True
            try:
                os.killpg(self.proc.pid, signal.SIGKILL)
            except OSError:
                self.proc.kill()
            try:
                self.proc.wait(timeout=10)
            except subprocess.TimeoutExpired:  # pragma: no cover - the kernel lost it
                log.error("px4 instance %d: pid %d survived SIGKILL", self.instance,
                          self.proc.pid)
        self._reap()

    def _reap(self) -> None:
        assert self.proc is not None
        try:  # stray px4-<command> clients of its rcS
            os.killpg(self.proc.pid, signal.SIGKILL)
        except OSError:
            pass
        if self.build.launcher is None:  # what run-px4-sitl removes after its px4
            for f in (f"/tmp/px4_lock-{self.instance}", f"/tmp/px4-sock-{self.instance}"):
                try:
                    os.unlink(f)
                except OSError:
                    pass
        if self._log is not None:
            self._log.close()
            self._log = None

    def stop_now(self, timeout_s: float | None = None) -> int | None:
        """SIGTERM, wait up to ``timeout_s`` (default ``grace_s``) without stepping, then
        SIGKILL: for PX4 before it booted, or when no clock can be stepped any more."""
        if self.proc is None:
            return None
        self.request_stop()
        deadline = time.monotonic() + (self.grace_s if timeout_s is None else timeout_s)
        while self.proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.05)
        if self.proc.poll() is None:
            self.kill()
        return self.poll()

    # ------------------------------------------------------------------ logs
    def collect_ulogs(self, dest: Path, stem: str = "px4") -> list[Path]:
        """Move the ULogs PX4 wrote (``WORKDIR/log/*/*.ulg``, in time order) to
        ``dest/STEM-1.ulg``, ``STEM-2.ulg``, ... (numbered on from those already there)."""
        found = sorted(self.workdir.glob("log/*/*.ulg"))
        have = len(list(dest.glob(f"{stem}-*.ulg")))
        out: list[Path] = []
        for i, f in enumerate(found, start=have + 1):
            target = dest / f"{stem}-{i}.ulg"
            shutil.move(str(f), target)
            out.append(target)
        return out
