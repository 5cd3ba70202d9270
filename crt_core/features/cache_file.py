"""The feature cache's file: a header with a checksum, then the ``torch.save`` payload, written atomically and
read back verified, both streamed in bounded memory (the payload is never copied in memory).

Layout: ``MAGIC`` (9 bytes) + the payload's sha256 (64 hex digits) + ``\n``, then the payload. A JSON manifest
(key, key fields, checksum, size, provenance) sits beside every file.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from pathlib import Path
from typing import Any

import torch

from crt_core.errors import UserError
from crt_core.paths import atomic_write_bytes

CACHE_FORMAT = 1
MAGIC = b"CRTFEAT1\n"
CACHE_SUFFIX = ".crtfeat"


class FeatureCacheError(UserError):
    """A cache file that cannot be used (bad header, checksum, payload or key)."""


HEADER_BYTES = len(MAGIC) + 65     # magic + 64 hex digits of the payload's sha256 + "\n"
CHUNK = 1 << 20


def _payload_sha256(f: Any, start: int) -> tuple[str, int]:
    """sha256 and length of an open file's bytes from ``start`` to the end, read in 1 MB chunks."""
    f.seek(start)
    h, n = hashlib.sha256(), 0
    for block in iter(lambda: f.read(CHUNK), b""):
        h.update(block)
        n += len(block)
    return h.hexdigest(), n


def save_store(store: Any, path: str | Path, key: str, fields: dict[str, Any] | None = None) -> None:
    """Write the store (a ``FeatureStore``: ``to_payload`` and ``provenance``) to ``path`` (header + checksum + payload) atomically, and a JSON manifest beside it.

    Streamed, in bounded memory: ``torch.save`` writes the payload straight into the temp file after a
    placeholder header, the checksum is computed by reading the file back in 1 MB chunks and patched into the
    header; no copy of the payload is ever held in memory (tests/test_scale_memory.py)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=path.name + ".", suffix=".tmp")
    try:
        with os.fdopen(fd, "w+b") as f:
            f.write(MAGIC + b"0" * 64 + b"\n")
            torch.save(store.to_payload(key), f)
            f.flush()
            digest, size = _payload_sha256(f, HEADER_BYTES)
            f.seek(len(MAGIC))
            f.write(digest.encode("ascii"))
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.unlink(tmp)
    manifest = {"key": key, "key_fields": fields, "payload_sha256": digest, "bytes": size,
                "provenance": store.provenance}
    atomic_write_bytes(path.with_suffix(".json"), json.dumps(manifest, indent=1, sort_keys=True, default=str).encode())


def read_payload(path: str | Path, key: str | None = None) -> dict[str, Any]:
    """The verified payload of a cache file. Raises :class:`FeatureCacheError` naming the file and the problem.

    Streamed: the checksum is computed over 1 MB chunks and ``torch.load`` reads the tensors from the open file,
    so only the tensors themselves are held in memory (not a copy of the file)."""
    path = Path(path)
    with open(path, "rb") as f:
        head = f.read(HEADER_BYTES)
        if len(head) < HEADER_BYTES or not head.startswith(MAGIC) or head[-1:] != b"\n":
            raise FeatureCacheError(f"{path}: not a feature cache file (bad header)")
        digest = head[len(MAGIC):-1].decode("ascii", "replace")
        if _payload_sha256(f, HEADER_BYTES)[0] != digest:
            raise FeatureCacheError(f"{path}: checksum mismatch (truncated or corrupt file)")
        f.seek(HEADER_BYTES)
        try:
            obj = torch.load(f, map_location="cpu", weights_only=True)
        except Exception as err:  # noqa: BLE001 - reported as a corrupt cache
            raise FeatureCacheError(f"{path}: unreadable payload ({type(err).__name__}: {err})") from None
    if not isinstance(obj, dict) or obj.get("format") != CACHE_FORMAT or "images" not in obj:
        raise FeatureCacheError(f"{path}: unexpected payload format")
    if key is not None and obj.get("key") != key:
        raise FeatureCacheError(f"{path}: stored key {str(obj.get('key'))[:16]}… does not match {key[:16]}…")
    return obj
