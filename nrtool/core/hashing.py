"""Content digests: the one sha256 helper of nrtool (files, bytes, short ids)."""

from __future__ import annotations

import hashlib
from pathlib import Path

__all__ = ["sha256_bytes", "sha256_file", "sha256_tree", "short_digest"]

_CHUNK = 1 << 20  # 1 MiB: large enough that Python's loop is no cost next to hashing


def sha256_file(path: str | Path) -> str:
    """The hex sha256 of the file at ``path``, read in 1 MiB chunks (constant memory).

    Raises:
        OSError: the file cannot be read (callers turn it into their own one-line error).
    """
    h = hashlib.sha256()
    with Path(path).open("rb") as fh:
        while chunk := fh.read(_CHUNK):
            h.update(chunk)
    return h.hexdigest()


def sha256_tree(path: str | Path) -> str:
    """The hex sha256 of a file, or of a folder: every file's relative name and digest, sorted.

    A folder's digest does not depend on the order the filesystem lists it in, nor on where
    the folder sits (names are relative, POSIX-style).

    Raises:
        OSError: a file cannot be read.
    """
    root = Path(path)
    if root.is_file():
        return sha256_file(root)
    h = hashlib.sha256()
    for p in sorted(q for q in root.rglob("*") if q.is_file()):
        h.update(p.relative_to(root).as_posix().encode() + b"\0")
        h.update(bytes.fromhex(sha256_file(p)))
    return h.hexdigest()


def sha256_bytes(data: bytes | str) -> str:
    """The hex sha256 of ``data`` (a ``str`` is hashed as UTF-8)."""
    return hashlib.sha256(data.encode() if isinstance(data, str) else data).hexdigest()


def short_digest(data: bytes | str, n: int = 12) -> str:
    """The first ``n`` hex digits of :func:`sha256_bytes` — for cache file names, not security."""
    return sha256_bytes(data)[:n]
