"""MAVLink 2 signing for the ground-station links: the key, the timestamp, the checking codec.

When a key is configured every incoming frame must carry a valid signature (unsigned, wrongly
signed, MAVLink 1 and replayed frames are dropped and counted by the dispatcher in
:mod:`.links`; no reply, as PX4 and ArduPilot do); outgoing frames are signed. The key is never
logged.
"""

from __future__ import annotations

import hashlib
import hmac
from pathlib import Path

from pymavlink.dialects.v20 import common as mavlink2

#: seconds between 1970-01-01 and 2015-01-01 (the MAVLink signing epoch)
_SIGNING_EPOCH_UNIX_S = 1420070400
# --------------------------------------------------------------------------- signing
#: Bytes read from a signing key file (64 hex digits and some whitespace fit many times).
_MAX_KEY_FILE_BYTES = 1024


def load_signing_key(source: bytes | str | Path) -> bytes:
    """The 32-byte signing key: raw ``bytes``, or a file holding 32 raw bytes or 64 hex
    digits (whitespace ignored). Raises ValueError naming the file, never showing the key."""
    if isinstance(source, bytes):
        data = source
        where = "signing key"
    else:
        path = Path(source)
        where = f"signing key file {path}"
        try:
            with path.open("rb") as fh:  # a key is 32 or ~65 bytes: never read a device whole
                data = fh.read(_MAX_KEY_FILE_BYTES + 1)
        except OSError as exc:
            raise ValueError(f"{where}: cannot read ({exc.strerror})") from None
        if len(data) > _MAX_KEY_FILE_BYTES:
            raise ValueError(f"{where}: expected 32 raw bytes or 64 hex digits, got a file of "
                             f"more than {_MAX_KEY_FILE_BYTES} bytes")
    if len(data) == 32:
        return data
    text = data.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    raise ValueError(f"{where}: expected 32 raw bytes or 64 hex digits")


def signing_timestamp(unix_s: float) -> int:
    """MAVLink signing timestamp (10 µs units since 2015-01-01) of a Unix time."""
    return int((unix_s - _SIGNING_EPOCH_UNIX_S) * 100_000)


class SigningCodec(mavlink2.MAVLink):  # type: ignore[misc]
    """pymavlink's codec with a signature check that verifies the signature BEFORE it records
    the stream's timestamp: pymavlink's own check stores the timestamp first, so one forged
    frame with a future timestamp would lock the real ground station out."""

    def __init__(self, src_system: int, src_component: int) -> None:
        super().__init__(None, src_system, src_component)
        self.last_failure = ""

    def check_signature(self, msgbuf: bytearray, srcSystem: int, srcComponent: int) -> bool:
        signing = self.signing
        h = hashlib.sha256()
        h.update(signing.secret_key)
        h.update(bytes(msgbuf[:-6]))
        if not hmac.compare_digest(h.digest()[:6], bytes(msgbuf[-6:])):
            self.last_failure = "bad_signature"
            return False
        link_id = msgbuf[-13]
        timestamp = int.from_bytes(bytes(msgbuf[-12:-6]), "little")
        key = (link_id, srcSystem, srcComponent)
        last = signing.stream_timestamps.get(key)
        if last is not None:
            if timestamp <= last:
                self.last_failure = "replayed"
                return False
        elif timestamp + 6_000_000 < signing.timestamp:  # 60 s in 10 µs units
            self.last_failure = "stale_stream"
            return False
        signing.stream_timestamps[key] = timestamp
        signing.timestamp = max(signing.timestamp, timestamp)
        return True
