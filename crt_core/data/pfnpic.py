"""PFN-PIC reader: the official jsonl files (docs/design.md §2) into the typed records of ``records.py``.

A dataset folder holds ``<lang>.<split>.jsonl`` (lang ``en`` or ``ja``, split ``train`` or ``validation``) and the
images under ``image_file/``. Each line is one image::

    {"image_file": "1.png", "pcd_file": "1.pcd",
     "objects": [{"dest_box": "tl", "bbox": {"x": 649.73, "y": 654.04, "width": 171.19, "height": 235.91},
                  "instructions": ["pick up the green sachet and put it in the upper left box", ...]}]}

Every line is checked field by field. A problem is a :class:`Problem` that names the file, the (1-based) line and
the field as a path such as ``objects[3].bbox.width``; the reader raises the first error as a :class:`DataError`,
the validator (``validate.py``) collects them all. Keys we do not know (the synthetic generator's
``"synthetic"``, say) are kept in ``extra`` and never needed.

- :func:`read_jsonl` / :func:`read_split`: parse only (no image access).
- The training path, which also checks every image and box, is :func:`crt_core.data.loading.load_scenes`; the
  validator that collects every problem is ``validate.py``. Both build on this module, never the reverse.
"""
from __future__ import annotations

import codecs
import json
import math
import warnings
from dataclasses import dataclass, field
from pathlib import Path, PurePosixPath, PureWindowsPath
from typing import Any, Iterator

from crt_core.data.records import DEST_CODES, BBox, Scene, SceneObject
from crt_core.errors import UserError

SPLITS = ("train", "validation")
LANGS = ("en", "ja")
IMAGE_DIR = "image_file"
ERROR, WARNING = "error", "warning"
FILE_FIELD = "<file>"     # the field named by problems about a whole file (line 0)
LINE_FIELD = "<line>"     # ... and by problems about a whole line (not UTF-8, not JSON)
SCENE_KEYS = ("image_file", "pcd_file", "objects")
OBJECT_KEYS = ("dest_box", "bbox", "instructions")
MAX_INSTRUCTION_WORDS = 200   # an instruction longer than this (whitespace words) is an error, not a sentence
MAX_WORD_CHARS = 64           # ... and so is a "word" longer than this many characters
BBOX_KEYS = ("x", "y", "width", "height")


@dataclass(frozen=True)
class Problem:
    """One thing wrong (``severity="error"``) or suspicious (``"warning"``) in a dataset file."""

    file: str
    line: int
    field: str
    message: str
    severity: str = ERROR

    def __str__(self) -> str:
        return f"{self.file}:{self.line}: field '{self.field}': {self.message}"

    def to_error(self) -> "DataError":
        return DataError(self.file, self.line, self.field, self.message)


class DataError(UserError):
    """Bad input data; ``str()`` is ``FILE:LINE: field 'FIELD': message``."""

    def __init__(self, file: str | Path, line: int, field: str, message: str) -> None:
        self.file, self.line, self.field, self.message = str(file), int(line), field, message
        super().__init__(f"{self.file}:{self.line}: field '{field}': {message}")

    def __reduce__(self):  # picklable across DataLoader workers despite the 4-argument __init__
        return (type(self), (self.file, self.line, self.field, self.message))


class DataWarning(UserWarning):
    """Something suspicious but usable in a dataset file (a blank line, a clipped box)."""


def split_path(data_dir: str | Path, name: str, lang: str = "en") -> Path:
    """``data_dir/<lang>.<name>.jsonl``, after checking ``name`` and ``lang``."""
    if name not in SPLITS:
        raise ValueError(f"unknown split {name!r}; choose one of {SPLITS}")
    if lang not in LANGS:
        raise ValueError(f"unknown language {lang!r}; choose one of {LANGS}")
    return Path(data_dir) / f"{lang}.{name}.jsonl"


def missing_file_problem(path: Path) -> Problem:
    """The problem for a split file that is not there, with a hint when the zip's ``dataset/`` is one level down."""
    msg = f"expected the file {path}, but it is missing" if not path.exists() else f"{path} is not a file"
    nested = path.parent / "dataset" / path.name
    if nested.is_file():
        msg += f" (found {nested}: pass {nested.parent} as the dataset directory)"
    return Problem(str(path), 0, FILE_FIELD, msg)


# ---------------------------------------------------------------------------------------------------------------
# One line → a Scene, collecting problems
# ---------------------------------------------------------------------------------------------------------------

@dataclass
class ParsedLine:
    """What one jsonl line gave: the scene (only when error-free) and what could be salvaged for further checks."""

    file: str
    line: int
    problems: list[Problem] = field(default_factory=list)
    scene: Scene | None = None
    image_file: str | None = None             # a usable image name even when other fields are bad
    boxes: list[tuple[int, BBox]] = field(default_factory=list)  # (object index, valid box)
    n_objects: int = 0
    n_instructions: int = 0

    def error(self, field_path: str, message: str) -> None:
        self.problems.append(Problem(self.file, self.line, field_path, message, ERROR))

    def warn(self, field_path: str, message: str) -> None:
        self.problems.append(Problem(self.file, self.line, field_path, message, WARNING))

    @property
    def n_errors(self) -> int:
        return sum(p.severity == ERROR for p in self.problems)


def _describe(value: Any) -> str:
    """A JSON type name plus a short repr, for messages: ``string '12'``."""
    kind = {type(None): "null", bool: "boolean", int: "number", float: "number", str: "string",
            list: "array", dict: "object"}.get(type(value), type(value).__name__)
    text = repr(value)
    return f"{kind} {text if len(text) <= 40 else text[:37] + '...'}"


def _number(value: Any, path: str, out: ParsedLine) -> float | None:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        out.error(path, f"expected a number, got {_describe(value)}")
        return None
    try:
        x = float(value)
    except OverflowError:
        out.error(path, "number too large to be a pixel coordinate")
        return None
    if not math.isfinite(x):
        out.error(path, f"must be a finite number, got {x}")
        return None
    return x


def _parse_bbox(value: Any, path: str, out: ParsedLine) -> BBox | None:
    if not isinstance(value, dict):
        out.error(path, f"expected an object with x, y, width, height, got {_describe(value)}")
        return None
    nums: dict[str, float] = {}
    for key in BBOX_KEYS:
        if key not in value:
            out.error(f"{path}.{key}", "missing")
        elif (x := _number(value[key], f"{path}.{key}", out)) is not None:
            nums[key] = x
    for key in ("width", "height"):
        if key in nums and nums[key] <= 0:
            out.error(f"{path}.{key}", f"must be > 0, got {nums[key]:g}")
            del nums[key]
    for key in value:
        if key not in BBOX_KEYS:
            out.warn(f"{path}.{key}", "unknown bbox key, ignored")
    return BBox(**nums) if len(nums) == 4 else None


def _is_unicode(text: str) -> bool:
    try:
        text.encode("utf-8")
    except UnicodeEncodeError:
        return False
    return True


def _parse_instructions(value: Any, path: str, out: ParsedLine) -> list[str] | None:
    if not isinstance(value, list):
        out.error(path, f"expected a list of strings, got {_describe(value)}")
        return None
    if not value:
        out.error(path, "empty list: every object needs at least one instruction")
        return None
    good = True
    for j, text in enumerate(value):
        if not isinstance(text, str):
            out.error(f"{path}[{j}]", f"expected a string, got {_describe(text)}")
            good = False
        elif not text.strip():
            out.error(f"{path}[{j}]", f"empty or whitespace-only instruction {text!r}")
            good = False
        elif not _is_unicode(text):
            out.error(f"{path}[{j}]", "not valid Unicode (a lone surrogate escape such as \\ud800)")
            good = False
        elif len(text.split()) > MAX_INSTRUCTION_WORDS:
            out.error(f"{path}[{j}]", f"instruction of {len(text.split())} words: more than the limit of "
                                      f"{MAX_INSTRUCTION_WORDS} (PFN-PIC's are about 5-40)")
            good = False
        elif max(len(w) for w in text.split()) > MAX_WORD_CHARS:
            out.error(f"{path}[{j}]", f"a word of {max(len(w) for w in text.split())} characters: more than the "
                                      f"limit of {MAX_WORD_CHARS}")
            good = False
    return list(value) if good else None


def _parse_object(value: Any, path: str, out: ParsedLine, index: int) -> SceneObject | None:
    if not isinstance(value, dict):
        out.error(path, f"expected an object, got {_describe(value)}")
        return None
    errors_before = out.n_errors
    bbox = dest = instructions = None
    if "bbox" not in value:
        out.error(f"{path}.bbox", "missing")
    elif (bbox := _parse_bbox(value["bbox"], f"{path}.bbox", out)) is not None:
        out.boxes.append((index, bbox))
    if "dest_box" not in value:
        out.error(f"{path}.dest_box", "missing")
    elif not isinstance(value["dest_box"], str) or value["dest_box"] not in DEST_CODES:
        out.error(f"{path}.dest_box", f"must be one of {', '.join(DEST_CODES)}, got {_describe(value['dest_box'])}")
    else:
        dest = value["dest_box"]
    if "instructions" not in value:
        out.error(f"{path}.instructions", "missing")
    else:
        instructions = _parse_instructions(value["instructions"], f"{path}.instructions", out)
        if isinstance(value["instructions"], list):
            out.n_instructions += len(value["instructions"])
    if out.n_errors > errors_before or bbox is None or dest is None or instructions is None:
        return None
    return SceneObject(bbox=bbox, dest_box=dest, instructions=instructions,
                       extra={k: v for k, v in value.items() if k not in OBJECT_KEYS})


def _check_image_name(value: Any, out: ParsedLine) -> str | None:
    if not isinstance(value, str):
        out.error("image_file", f"expected a file name string, got {_describe(value)}")
        return None
    if not value.strip():
        out.error("image_file", "empty file name")
        return None
    if "\x00" in value or not _is_unicode(value):
        out.error("image_file", f"not a usable file name: {value!r}")
        return None
    for pure in (PurePosixPath(value), PureWindowsPath(value)):
        if pure.is_absolute() or ".." in pure.parts or pure.drive:
            out.error("image_file", f"must be a name inside {IMAGE_DIR}/, got {value!r}")
            return None
    return value


def parse_record(record: Any, file: str, line: int, image_dir: str | Path | None) -> ParsedLine:
    """A decoded JSON value → a :class:`ParsedLine` with every problem of the record."""
    out = ParsedLine(file=file, line=line)
    if not isinstance(record, dict):
        out.error(LINE_FIELD, f"expected a JSON object per line, got {_describe(record)}")
        return out
    image_file = None
    if "image_file" not in record:
        out.error("image_file", "missing")
    else:
        image_file = out.image_file = _check_image_name(record["image_file"], out)
    pcd_file = record.get("pcd_file")
    if pcd_file is not None and not isinstance(pcd_file, str):
        out.error("pcd_file", f"expected a string or null, got {_describe(pcd_file)}")
    objects: list[SceneObject | None] = []
    if "objects" not in record:
        out.error("objects", "missing")
    elif not isinstance(record["objects"], list):
        out.error("objects", f"expected a list of objects, got {_describe(record['objects'])}")
    else:
        out.n_objects = len(record["objects"])
        if not record["objects"]:
            out.warn("objects", "empty list: this image gives no samples")
        objects = [_parse_object(o, f"objects[{i}]", out, i) for i, o in enumerate(record["objects"])]
    if out.n_errors == 0 and image_file is not None and all(o is not None for o in objects):
        out.scene = Scene(image_file=image_file, objects=objects, pcd_file=pcd_file,  # type: ignore[arg-type]
                          image_path=None if image_dir is None else str(Path(image_dir) / image_file),
                          source=file, line=line, extra={k: v for k, v in record.items() if k not in SCENE_KEYS})
    return out


def parse_line(text: str, file: str, line: int, image_dir: str | Path | None) -> ParsedLine:
    """One jsonl line (already decoded) → a :class:`ParsedLine`."""
    duplicates: list[str] = []

    def pairs_hook(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
        keys = [k for k, _ in pairs]
        duplicates.extend(sorted({k for k in keys if keys.count(k) > 1}))
        return dict(pairs)

    try:
        record = json.loads(text, object_pairs_hook=pairs_hook)
    except json.JSONDecodeError as err:
        out = ParsedLine(file=file, line=line)
        out.error(LINE_FIELD, f"not valid JSON: {err.msg} at column {err.colno}")
        return out
    except RecursionError:
        out = ParsedLine(file=file, line=line)
        out.error(LINE_FIELD, "not usable JSON: nested too deeply")
        return out
    out = parse_record(record, file, line, image_dir)
    for key in duplicates:
        out.warn(key, "key appears twice in one JSON object; the last value is used")
    return out


def iter_parsed_lines(path: str | Path, image_dir: str | Path | None = None) -> Iterator[ParsedLine]:
    """Every non-blank line of a jsonl file, parsed. Raises ``OSError`` when the file cannot be read."""
    path = Path(path)
    file = str(path)
    with open(path, "rb") as fh:
        for lineno, raw in enumerate(fh, 1):
            raw = raw.rstrip(b"\n").rstrip(b"\r")
            bom = lineno == 1 and raw.startswith(codecs.BOM_UTF8)
            raw = raw[len(codecs.BOM_UTF8):] if bom else raw
            try:
                text = raw.decode("utf-8")
            except UnicodeDecodeError as err:
                out = ParsedLine(file=file, line=lineno)
                out.error(LINE_FIELD, f"bytes are not valid UTF-8 (byte {err.start + 1} of the line is "
                                      f"{raw[err.start:err.start + 1]!r}); the file must be UTF-8")
                yield out
                continue
            if not text.strip():
                out = ParsedLine(file=file, line=lineno)
                out.warn(LINE_FIELD, "blank line, skipped")
                yield out
                continue
            out = parse_line(text, file, lineno, image_dir)
            if bom:
                out.warn(LINE_FIELD, "file starts with a UTF-8 byte-order mark, ignored")
            yield out


def warn_all(problems: list[Problem]) -> None:
    for p in problems:
        if p.severity == WARNING:
            warnings.warn(str(p), DataWarning, stacklevel=3)


def read_jsonl(path: str | Path, image_dir: str | Path | None = None) -> list[Scene]:
    """Read one PFN-PIC jsonl file. ``image_dir`` defaults to ``image_file/`` beside it (the PFN-PIC layout).

    Raises :class:`DataError` on the first bad line; warnings (blank lines, ...) go to ``warnings`` as
    :class:`DataWarning`. Images are not opened here; :func:`crt_core.data.loading.load_scenes` checks them.
    """
    path = Path(path)
    if not path.is_file():
        raise missing_file_problem(path).to_error()
    image_dir = path.parent / IMAGE_DIR if image_dir is None else Path(image_dir)
    scenes: list[Scene] = []
    try:
        for parsed in iter_parsed_lines(path, image_dir):
            for p in parsed.problems:
                if p.severity == ERROR:
                    raise p.to_error()
            warn_all(parsed.problems)
            if parsed.scene is not None:
                scenes.append(parsed.scene)
    except OSError as err:
        raise DataError(path, 0, FILE_FIELD, f"cannot read the file: {err.strerror or err}") from None
    return scenes


def read_split(data_dir: str | Path, name: str, lang: str = "en") -> list[Scene]:
    """``data_dir/<lang>.<name>.jsonl`` with images under ``data_dir/image_file/``."""
    return read_jsonl(split_path(data_dir, name, lang), Path(data_dir) / IMAGE_DIR)
