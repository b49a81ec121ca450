"""MAVLink 2 signing keys from files.

A key file holds one of (surrounding whitespace ignored):

* 64 hexadecimal digits - the 32-byte secret key itself;
* exactly 32 raw bytes;
* anything else - a passphrase, hashed with SHA-256 into the key, which is what MAVProxy's
  ``signing setup PASSPHRASE`` does, so the same passphrase works on both sides.
"""

from __future__ import annotations

import hashlib
from pathlib import Path

from sim_plant.errors import PlantConfigError

__all__ = ["key_from_bytes", "load_signing_key"]


def key_from_bytes(raw: bytes) -> bytes:
    """The 32-byte secret key encoded by a key file's content ``raw``."""
    if len(raw) == 32 and raw.strip() == raw and not _is_text(raw):
        return raw
    text = raw.decode("utf-8", errors="strict").strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text)
        except ValueError:
            pass
    if not text:
        raise ValueError("empty key file")
    return hashlib.sha256(text.encode("utf-8")).digest()


def _is_text(raw: bytes) -> bool:
    try:
        raw.decode("ascii")
    except UnicodeDecodeError:
        return False
    return raw.isascii() and all(32 <= b < 127 for b in raw)


def load_signing_key(path: str | Path) -> bytes:
    """Read a key file; raise :class:`PlantConfigError` naming the file on any problem."""
    p = Path(path)
    try:
        raw = p.read_bytes()
    except OSError as exc:
        raise PlantConfigError(f"{p}: cannot read signing key: {exc.strerror or exc}") from None
    try:
        return key_from_bytes(raw)
    except (ValueError, UnicodeDecodeError) as exc:
        raise PlantConfigError(f"{p}: not a signing key ({exc}); expected 64 hex digits, "
                               f"32 raw bytes or a passphrase") from None
