"""Where things live, and how a file is written, read and hashed safely.

Relative paths in configs are taken from the project root, so the CLI, the tests and the notebooks (which run
inside ``notebooks/``) all see the same ``data/``, ``cache/`` and ``results/``. Writes are atomic (a temporary file
in the same folder, fsync'ed, then ``os.replace``), so a process killed at any moment leaves the old file or the
new one, never half of one. A JSON file that cannot be read names the file, line and column.
"""
from __future__ import annotations

import hashlib
import json
import os
import tempfile
from functools import lru_cache
from pathlib import Path
from typing import Any

from crt_core.errors import UserError, checked_file


def project_root() -> Path:
    """``$CRT_ROOT`` if set, else the nearest folder above the cwd holding this project's pyproject.toml,
    else the checkout that holds this package, else the cwd."""
    env = os.environ.get("CRT_ROOT")
    if env:
        return Path(env).resolve()
    for folder in [Path.cwd(), *Path.cwd().parents]:
        pyproject = folder / "pyproject.toml"
        if pyproject.is_file() and 'name = "crt-core"' in pyproject.read_text(encoding="utf-8", errors="replace"):
            return folder
    here = Path(__file__).resolve().parents[1]
    if (here / "pyproject.toml").is_file():
        return here
    return Path.cwd()


def resolve(path: str | os.PathLike) -> Path:
    """An absolute path; relative ones are taken from :func:`project_root`."""
    p = Path(path)
    return p if p.is_absolute() else project_root() / p


def display_path(path: str | os.PathLike) -> str:
    """How a path is shown in anything we commit (tables, notebooks, provenance): relative to the project root
    when inside it, ``<site-packages>/...`` inside an installed package, else as given. No machine's absolute
    path ends up in a committed file this way."""
    p = Path(path)
    if not p.is_absolute():
        return str(p)
    p = p.resolve()
    try:
        return str(p.relative_to(project_root()))
    except ValueError:
        pass
    parts = p.parts
    if "site-packages" in parts:
        return str(Path("<site-packages>", *parts[parts.index("site-packages") + 1:]))
    return str(p)


def display_paths(obj: Any) -> Any:
    """``obj`` (JSON-like: dicts, lists, strings) with every absolute-path string shown by :func:`display_path`;
    used where provenance is written to files that get committed (run config, summary, metrics)."""
    if isinstance(obj, dict):
        return {k: display_paths(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [display_paths(v) for v in obj]
    if isinstance(obj, os.PathLike) or (isinstance(obj, str) and obj.startswith(os.sep) and "\n" not in obj
                                        and len(obj) < 4096):
        return display_path(obj)
    return obj


def shared_reference_dir() -> Path | None:
    """``../shared/reference`` beside the checkout (developers and CI only), or None."""
    ref = project_root().parent / "shared" / "reference"
    return ref if ref.is_dir() else None


def _fsync_dir(folder: Path) -> None:
    """fsync a directory so the rename itself is durable (no-op where the OS does not allow it)."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    """Write ``data`` to ``path`` atomically: temp file in the same folder, fsync, ``os.replace``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.chmod(tmp, 0o644)   # mkstemp makes 0600; a checkpoint is an ordinary file
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    _fsync_dir(path.parent)


def read_json(path: str | Path) -> Any:
    """A JSON file's content; a missing file raises :class:`crt_core.errors.InputNotFound`, a folder, a device, a
    truncated or non-JSON file :class:`crt_core.errors.UserError`, each naming the file (and the line and column:
    ``metrics.json: line 3, column 1: not valid JSON ...``)."""
    path = checked_file(path, "JSON file")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as err:
        raise UserError(f"{path}: not UTF-8 text ({err})") from None
    try:
        return json.loads(text)
    except json.JSONDecodeError as err:
        raise UserError(f"{path}: line {err.lineno}, column {err.colno}: not valid JSON ({err.msg}); the file is "
                        f"truncated or corrupt: delete it (and rerun what wrote it)") from None
    except RecursionError:
        raise UserError(f"{path}: line 1: JSON nested too deep to read; the file is corrupt") from None


def atomic_write_text(path: str | Path, text: str) -> None:
    atomic_write_bytes(path, text.encode("utf-8"))


def sha256_file(path: str | Path) -> str:
    """sha256 of a file's bytes, hex (memoised on path, size and mtime: the feature cache hashes every image on each
    key, and an unchanged file is not read twice)."""
    p = Path(path).resolve()
    st = p.stat()
    return _sha256_cached(str(p), st.st_size, st.st_mtime_ns)


@lru_cache(maxsize=256)
def _sha256_cached(path: str, size: int, mtime_ns: int) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for chunk in iter(lambda: f.read(1 << 20), b""):
            h.update(chunk)
    return h.hexdigest()


def clear_hash_memo() -> None:
    """Forget the memoised file hashes (so the next :func:`sha256_file` re-reads every file)."""
    _sha256_cached.cache_clear()
