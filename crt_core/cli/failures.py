"""How ``crt`` reports a failure: the exit code and the one line of an exception (:func:`classify`), as
crt_core.errors defines them: a user error exits 2, an environment failure 3 (disk full, a read-only folder, a
permission denied, Java), anything else is a bug of the library (None here; the CLI exits 1)."""
from __future__ import annotations

import errno

from crt_core.errors import EXIT_BAD_INPUT, EXIT_ENVIRONMENT, EnvironmentFailure, UserError

# What torch's RuntimeError says when a checkpoint or cache write meets a full disk (torch.save's zip writer)
TORCH_DISK_FULL = ("No space left on device", "file write failed", "unexpected pos")
DISK_FULL_HINT = "free space (or point the run/cache folder elsewhere) and rerun; finished work is kept and runs resume"


def _where(err: OSError) -> str:
    return f"{err.filename}: " if err.filename else ""


def _classify_os_error(err: OSError) -> tuple[int, str] | None:
    """Disk full, a read-only folder or a permission denied (3), or a path that exists or is a folder where a new
    file is needed (2), naming the path; None for any other ``OSError``."""
    if err.errno in (errno.ENOSPC, errno.EDQUOT):
        return EXIT_ENVIRONMENT, f"{_where(err)}disk full ({err.strerror or err}): {DISK_FULL_HINT}"
    if err.errno == errno.EROFS:
        return EXIT_ENVIRONMENT, (f"{_where(err)}read-only file system ({err.strerror or err}): point the output "
                                  f"option at a writable folder")
    if err.errno in (errno.EACCES, errno.EPERM):
        return EXIT_ENVIRONMENT, (f"{_where(err)}permission denied ({err.strerror or err}): make it readable and "
                                  f"writable for you, or point the option at another folder")
    if isinstance(err, FileExistsError):
        return EXIT_BAD_INPUT, f"{_where(err)}already exists ({err.strerror or err}): remove it or choose another path"
    if isinstance(err, IsADirectoryError):
        return EXIT_BAD_INPUT, f"{_where(err)}is a directory, not a file ({err.strerror or err})"
    if isinstance(err, NotADirectoryError):
        return EXIT_BAD_INPUT, f"{_where(err)}a part of this path is a file, not a folder ({err.strerror or err})"
    return None


def classify(err: BaseException) -> tuple[int, str] | None:
    """(exit code, one-line message) of a user error (2) or an environment failure (3); None for anything else,
    which is a bug of the library (crt_core.errors says which is which)."""
    if isinstance(err, EnvironmentFailure):
        return EXIT_ENVIRONMENT, str(err)
    if isinstance(err, OSError) and not isinstance(err, UserError):
        verdict = _classify_os_error(err)
        if verdict is not None:
            return verdict
    if isinstance(err, RuntimeError) and any(text in str(err) for text in TORCH_DISK_FULL):
        return EXIT_ENVIRONMENT, f"disk full while writing a file ({str(err).strip()}): {DISK_FULL_HINT}"
    if isinstance(err, UserError):
        text = str(err.args[0]) if isinstance(err, KeyError) and err.args else str(err)
        if isinstance(err, OSError) and err.filename and str(err.filename) not in text:
            text = f"{err.filename}: {text}"
        return EXIT_BAD_INPUT, text
    return None
