"""The files of an exported model folder (:mod:`crt_core.experiments.export`), the check of its shipped
vocabulary and which checkpoint a ``--checkpoint`` path names, which ``crt generate`` uses (kept apart from the export so that generating does not import the exporter).
"""
from __future__ import annotations

import hashlib
import json
from pathlib import Path

from crt_core.data.vocab import Vocabulary
from crt_core.errors import UserError
from crt_core.paths import read_json

MODEL_FILE, VOCAB_FILE, CONFIG_FILE, MANIFEST_FILE, CARD_FILE = ("model.pt", "vocab.json", "config.json",
                                                                 "export.json", "MODEL_CARD.md")
EXPORT_FORMAT = "crt_core.export/1"


class ExportError(UserError):
    """A run that cannot be exported, or an exported folder that does not check out (names the file)."""


def vocab_sha256(vocab: Vocabulary) -> str:
    """The sha256 of the vocabulary's tokens in order (what decoding depends on)."""
    return hashlib.sha256(json.dumps(list(vocab.itos)).encode("utf-8")).hexdigest()


def shipped_vocabulary(checkpoint: str | Path, vocab_size: int) -> Vocabulary | None:
    """The vocabulary shipped beside an exported checkpoint, checked against it; None when there is none
    (a run's ``best.pt``). Raises :class:`ExportError` naming the file when it does not fit."""
    folder = Path(checkpoint).parent
    vocab_file, manifest_file = folder / VOCAB_FILE, folder / MANIFEST_FILE
    if not vocab_file.is_file():
        return None
    if not manifest_file.is_file():
        raise ExportError(f"{manifest_file}: missing beside {vocab_file} (cannot tell which model the vocabulary "
                          f"belongs to); re-export the model with `crt export-model`")
    manifest = read_json(manifest_file)
    try:
        vocab = Vocabulary.load(vocab_file)
    except (KeyError, TypeError, ValueError) as err:
        raise ExportError(f"{vocab_file}: not a vocabulary file ({type(err).__name__}: {err})") from None
    if len(vocab) != vocab_size:
        raise ExportError(f"{vocab_file}: {len(vocab)} tokens but the checkpoint's field 'config.model.vocab_size' "
                          f"is {vocab_size}")
    if manifest.get("vocab_sha256") != vocab_sha256(vocab):
        raise ExportError(f"{manifest_file}: field 'vocab_sha256' does not match {vocab_file} (edited or from "
                          f"another export)")
    return vocab


CHECKPOINT_HELP = ("a checkpoint file (a run's best.pt or last.pt, or an exported model's model.pt) or a folder "
                   "holding one: an exported model folder (crt export-model, e.g. models/default/: its model.pt, "
                   "no dataset needed) or a run folder (its best.pt)")
FOLDER_CHECKPOINTS = ("model.pt", "best.pt")     # what a folder given as --checkpoint is searched for, in order


def checkpoint_file(checkpoint: str | Path) -> Path:
    """The checkpoint file ``--checkpoint`` names (:data:`CHECKPOINT_HELP`): the file itself, or in a folder its
    ``model.pt`` (an exported model folder) else its ``best.pt`` (a run folder). :class:`ExportError` naming the
    path when there is none (``crt generate`` reports it as bad input, exit 2)."""
    path = Path(checkpoint)
    if path.is_dir():
        for name in FOLDER_CHECKPOINTS:
            if (path / name).is_file():
                return path / name
        raise ExportError(f"{path}: folder has no {' or '.join(FOLDER_CHECKPOINTS)} (an exported model folder "
                          f"holds model.pt, a trained run folder best.pt)")
    if not path.is_file():
        raise ExportError(f"{path}: checkpoint file not found")
    return path
