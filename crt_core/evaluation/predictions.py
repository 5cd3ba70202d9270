"""A run's ``predictions.jsonl``: one line per test (image, object), ``{"key", "dest_box", "prediction",
"references"}`` (plus optional columns), written by :func:`write_predictions` and read back, every line checked, by
:func:`load_predictions`. Every scorer that works from a run folder reads it through here."""
from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from crt_core.data.records import DEST_CODES, Scene, ref_key
from crt_core.errors import UserError


def destination_gold(scenes: list[Scene]) -> dict[str, str]:
    """The requested destination of each (image, object)."""
    return {ref_key(s.image_file, i): o.dest_box for s in scenes for i, o in enumerate(s.objects)}


PREDICTION_FIELDS = ("key", "dest_box", "prediction", "references")


class PredictionsError(UserError):
    """A predictions.jsonl line that cannot be used; the message names the file, line and field."""


def load_predictions(path: str | Path, required: tuple[str, ...] = PREDICTION_FIELDS) -> dict[str, dict[str, Any]]:
    """A run's ``predictions.jsonl`` (written by :func:`run_one`) → {key: row}, every line checked.

    ``required`` names the fields the caller needs (``key`` always). Keys must be ``<image>#<object index>``
    (:func:`crt_core.data.records.ref_key`) and appear once; ``dest_box`` must be a bin code; ``prediction`` a
    string; ``references`` a non-empty list of strings.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: predictions file not found (has the run finished?)")
    out: dict[str, dict[str, Any]] = {}
    with open(path, encoding="utf-8") as f:
        for line_no, line in enumerate(f, 1):
            if not line.strip():
                continue
            where = f"{path}: line {line_no}"
            try:
                row = json.loads(line)
            except json.JSONDecodeError as err:
                raise PredictionsError(f"{where}: not valid JSON ({err})") from None
            if not isinstance(row, dict):
                raise PredictionsError(f"{where}: expected a JSON object")
            for name in ("key", *required):
                if name not in row:
                    raise PredictionsError(f"{where}: field {name!r} is missing")
            key = row["key"]
            if not (isinstance(key, str) and "#" in key and key.rsplit("#", 1)[1].isdigit()):
                raise PredictionsError(f"{where}: field 'key': {key!r} is not '<image>#<object index>'")
            if "prediction" in required and not isinstance(row["prediction"], str):
                raise PredictionsError(f"{where}: field 'prediction' must be a string")
            if "references" in required and not (isinstance(row["references"], list) and row["references"]
                                                 and all(isinstance(r, str) for r in row["references"])):
                raise PredictionsError(f"{where}: field 'references' must be a non-empty list of strings")
            if "dest_box" in required and row["dest_box"] not in DEST_CODES:
                raise PredictionsError(f"{where}: field 'dest_box': {row['dest_box']!r} is not one of {DEST_CODES}")
            if key in out:
                raise PredictionsError(f"{where}: field 'key': {key!r} appears twice")
            out[key] = row
    if not out:
        raise PredictionsError(f"{path}: no predictions")
    return out


def write_predictions(path: Path, predictions: dict[str, str], scenes: list[Scene],
                      extra: dict[str, dict[str, str]] | None = None) -> None:
    """``predictions.jsonl`` (read by :func:`load_predictions`), via a .tmp file: per key (sorted) its bin, the
    sentence, ``extra`` columns ({column: {key: value}}) and the references."""
    gold = destination_gold(scenes)
    refs = {ref_key(s.image_file, i): o.instructions for s in scenes for i, o in enumerate(s.objects)}
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w", encoding="utf-8") as f:
        for key, sentence in sorted(predictions.items()):
            row = {"key": key, "dest_box": gold[key], "prediction": sentence,
                   **{name: col[key] for name, col in (extra or {}).items()}, "references": refs[key]}
            f.write(json.dumps(row, ensure_ascii=False) + "\n")
    tmp.replace(path)
