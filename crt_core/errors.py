"""The two kinds of failure the ``crt`` command reports without a traceback; anything else is a bug.

- :class:`UserError`: the user's input is wrong (a data file, a checkpoint, an option, a sheet). Validators and
  option checks raise it (or one of its subclasses, which name the file, line and field); the CLI exits 2. It is
  a ``ValueError``, so callers that catch ``ValueError`` keep working.
- :class:`EnvironmentFailure`: something the machine lacks or did wrong (Java missing or hung, disk full); the CLI
  exits 3. It is a ``RuntimeError``, so callers that degrade gracefully (SPICE's "n/a with the reason") still
  catch it. :class:`JavaError` is Java missing, failing, or a Java process (PTB tokenizer, METEOR, SPICE) hung past
  :func:`crt_core.evaluation.java.java_timeout`.

Any other exception is a bug in the library: the CLI exits 1 and says to rerun with ``--debug`` for the traceback
(:func:`crt_core.cli.commands.main`, which also classifies the ``OSError``s of the machine: disk full, a read-only
folder and a permission denied exit 3, an existing path where a new one is needed exits 2).
:data:`EXIT_CODES` lists every exit code the command uses; ``crt --help`` and the README's table print it.
"""
from __future__ import annotations

import stat
from pathlib import Path


class UserError(ValueError):
    """The user's input is wrong: printed without a traceback, exit code 2."""


class InputNotFound(UserError, FileNotFoundError):
    """A file or folder the user named does not exist (also a ``FileNotFoundError``)."""


class UnknownKey(UserError, KeyError):
    """A key the user's file names (a prediction's "<image>#<object>", a run id) is not in the data (also a
    ``KeyError``)."""


class EnvironmentFailure(RuntimeError):
    """Something the machine lacks or did wrong (not the user's input): exit code 3."""


class JavaError(EnvironmentFailure):
    """Java missing, failing or hung."""


EXIT_OK, EXIT_BUG, EXIT_BAD_INPUT, EXIT_ENVIRONMENT, EXIT_INTERRUPTED = 0, 1, 2, 3, 130
# Every exit code the command uses and what it means; `crt --help` and the README's table print exactly these.
EXIT_CODES: dict[int, str] = {
    EXIT_OK: "OK (`crt data validate`: the folder is clean)",
    EXIT_BUG: "a bug in crt_core itself: one line and a hint, `--debug` shows the traceback (please report it); "
              "also `crt reproduce` when a notebook fails (the failing cell is named, the partial notebook kept)",
    EXIT_BAD_INPUT: "bad input: one line naming the file, line and field, or the option; also a usage error "
                    "(unknown option or subcommand), `crt data validate` finding problems (all listed) and "
                    "`crt reproduce` finding no notebooks",
    EXIT_ENVIRONMENT: "the environment failed: disk full, a read-only folder or a permission denied (the path "
                      "named), Java missing or hung (`$CRT_JAVA_TIMEOUT`)",
    EXIT_INTERRUPTED: "interrupted (Ctrl-C)",
}


def checked_file(path: str | Path, what: str = "file") -> Path:
    """``path`` when it is a regular file; else :class:`InputNotFound` ("not found") or :class:`UserError` ("is a
    directory", "is not a regular file"), naming the path and ``what`` it should be."""
    p = Path(path)
    try:
        mode = p.stat().st_mode
    except FileNotFoundError:
        raise InputNotFound(f"{p}: {what} not found") from None
    except NotADirectoryError:
        raise InputNotFound(f"{p}: {what} not found (a parent of it is a file)") from None
    if stat.S_ISDIR(mode):
        raise UserError(f"{p}: is a directory, not a {what}")
    if not stat.S_ISREG(mode):
        raise UserError(f"{p}: is not a regular file (a device, pipe or socket), not a {what}")
    return p


def checked_folder(path: str | Path, what: str = "folder") -> Path:
    """``path`` when it is a directory; else :class:`InputNotFound` or :class:`UserError` ("is a file")."""
    p = Path(path)
    if p.is_dir():
        return p
    if p.exists():
        raise UserError(f"{p}: is a file, not a {what}")
    raise InputNotFound(f"{p}: {what} not found")


def exit_codes_text() -> str:
    """The exit codes as `crt --help` prints them, one per line."""
    return "\n".join(f"  {code:>3}  {meaning}" for code, meaning in EXIT_CODES.items())
