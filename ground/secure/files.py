"""Writing a profile's files: directories 0700, secrets 0600, every file written atomically
(a temporary file in the same directory, fsync, rename), so that a crash or a full disk never
leaves a half-written key that a process would later load."""

from __future__ import annotations

import contextlib
import os
import shutil
from pathlib import Path

from gscommon.secure import SecureError

__all__ = ["copy_file", "make_dir", "write_file"]


def make_dir(path: Path) -> Path:
    """``path`` (and missing parents) as a directory private to this user (0700)."""
    try:
        path.mkdir(mode=0o700, parents=True, exist_ok=True)
        os.chmod(path, 0o700)  # mkdir's mode is masked by the umask; exist_ok keeps modes
    except OSError as exc:
        raise SecureError(f"{path}: cannot create it: {exc.strerror or exc}") from None
    return path


def write_file(path: Path, data: bytes, secret: bool) -> Path:
    """Write ``data`` to ``path`` atomically, mode 0600 if ``secret`` else 0644."""
    mode = 0o600 if secret else 0o644
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    try:
        fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW, 0o600)
        try:
            os.write(fd, data)
            os.fchmod(fd, mode)
            os.fsync(fd)
        finally:
            os.close(fd)
        os.replace(tmp, path)
    except OSError as exc:
        with contextlib.suppress(OSError):
            tmp.unlink()
        raise SecureError(f"{path}: cannot write it: {exc.strerror or exc}") from None
    return path


def copy_file(src: Path, dst: Path) -> Path:
    """Copy ``src`` to ``dst`` keeping it secret (0600) if ``src`` is not world-readable."""
    try:
        data = src.read_bytes()
        secret = not (src.stat().st_mode & 0o004)
    except OSError as exc:
        raise SecureError(f"{src}: cannot read it: {exc.strerror or exc}") from None
    return write_file(dst, data, secret)


def remove_tree(path: Path) -> None:
    """Remove a profile subtree being replaced (``init --force``)."""
    if path.is_dir() and not path.is_symlink():
        shutil.rmtree(path)
    elif path.exists() or path.is_symlink():
        path.unlink()
