"""Atomic file writes: a file appears complete or not at all (numpy and the standard library only)."""
from __future__ import annotations

import contextlib
import hashlib
import os
import shutil
import tempfile
from pathlib import Path

__all__ = ["atomic_file", "atomic_folder", "replace_folder"]


@contextlib.contextmanager
def atomic_file(path, mode: str = "wb", encoding: str | None = None, newline: str | None = None):
    """Open a temporary file beside ``path`` (same folder, so the rename is atomic), yield it,
    and rename it to ``path`` when the block ends without an exception; on an exception the
    temporary file is removed and ``path`` is untouched. The parent folder is created. The
    file gets the usual mode (0666 minus the umask), not mkstemp's private 0600; it is
    flushed to disk before the rename.

        with atomic_file("out.json", "w") as f:
            json.dump(obj, f)
    """
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{p.name}.", suffix=".tmp", dir=str(p.parent))
    try:
        with os.fdopen(fd, mode, encoding=encoding, newline=newline) as f:
            yield f
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, p)
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


def replace_folder(tmp, final) -> None:
    """Put the finished folder ``tmp`` at ``final`` (same parent folder). An existing
    ``final`` is first moved aside into a hidden ``.<name>.old-*`` folder beside it and
    removed only once ``tmp`` is in place, so at every instant ``final`` is either the old
    folder or the new one, never missing or half-deleted; if the swap fails the old folder is
    put back."""
    tmp, final = Path(tmp), Path(final)
    if not final.exists():
        os.replace(tmp, final)
        return
    old = Path(tempfile.mkdtemp(prefix=f".{final.name}.old-", dir=str(final.parent)))
    os.replace(final, old / "folder")
    try:
        os.replace(tmp, final)
    except BaseException:
        os.replace(old / "folder", final)
        shutil.rmtree(old, ignore_errors=True)
        raise
    shutil.rmtree(old, ignore_errors=True)


@contextlib.contextmanager
def atomic_folder(path):
    """Yield a temporary folder beside ``path`` (mode 0755) to fill; when the block ends
    without an exception it replaces ``path`` (:func:`replace_folder`: an existing folder is
    moved aside first and removed after), otherwise it is removed and ``path`` is untouched.
    The caller decides whether an existing ``path`` may be replaced."""
    p = Path(path)
    p.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{p.name}.partial-", dir=str(p.parent)))
    os.chmod(tmp, 0o755)  # mkdtemp makes it private; the result is an ordinary folder
    try:
        yield tmp
        replace_folder(tmp, p)
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise


def sha256_file(path) -> str:
    """Hex SHA-256 of a file's bytes, read in 1 MiB blocks."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()
