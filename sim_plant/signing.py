"""MAVLink 2 signing keys from files, for ``--signing-key``: the parser is shared with the
agent's ``--mavlink-key`` (gscommon/mavsign.py, which describes the formats); this module
only turns its error into the plant's configuration error."""

from __future__ import annotations

from pathlib import Path

from gscommon.mavsign import SigningKeyError, key_from_bytes, load_key
from sim_plant.errors import PlantConfigError

__all__ = ["key_from_bytes", "load_signing_key"]


def load_signing_key(path: str | Path) -> bytes:
    """Read a key file; raise :class:`PlantConfigError` naming the file on any problem."""
    try:
        return load_key(path, "--signing-key")
    except SigningKeyError as exc:
        raise PlantConfigError(str(exc)) from None
