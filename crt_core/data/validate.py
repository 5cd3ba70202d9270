"""PFN-PIC validator: every line, every image and every box of a dataset folder, with ALL problems reported.

``validate_dataset(DIR)`` checks ``<lang>.train.jsonl`` and ``<lang>.validation.jsonl`` (field by field, as the
reader does: see ``pfnpic.py``), that every referenced image exists and decodes (PIL ``open`` + ``load``), that
every box overlaps its image (wholly outside: error; partly outside: warning, it will be clipped), and that no
image appears twice, within a file or across the two split files of one language (that would leak test images
into training). ``validate_command`` is ``crt data validate DIR``: one line per problem, a summary, exit 0 or 2.
"""
from __future__ import annotations

import errno
import os
import sys
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from pathlib import Path
from typing import TextIO

from PIL import Image

from crt_core.data.pfnpic import (ERROR, FILE_FIELD, IMAGE_DIR, LANGS, SPLITS, WARNING, ParsedLine, Problem,
                                  iter_parsed_lines, missing_file_problem, split_path)
from crt_core.data.records import BBox

# ---------------------------------------------------------------------------------------------------------------
# Images and boxes
# ---------------------------------------------------------------------------------------------------------------

def probe_image(path: Path, decode: bool = True) -> tuple[tuple[int, int] | None, str | None]:
    """``((width, height), None)`` for a usable image, else ``(None, reason)``.

    The size comes from the header (``Image.open(...).size``, cheap); ``decode=True`` also decodes every pixel
    (``img.load()``) so truncated or corrupt files are caught.
    """
    try:
        if not path.exists():
            return None, f"image not found: {path}"
        if not path.is_file():
            return None, f"image path is not a file: {path}"
        with Image.open(path) as img:
            size = (int(img.size[0]), int(img.size[1]))
            if decode:
                img.load()
    except Exception as err:  # PIL raises many types (OSError, SyntaxError, zlib.error, DecompressionBombError)
        return None, f"corrupt or unreadable image {path}: {type(err).__name__}: {err}"
    if size[0] <= 0 or size[1] <= 0:
        return None, f"image {path} has size {size[0]}x{size[1]}"
    return size, None


def box_bounds_problem(box: BBox, size: tuple[int, int]) -> tuple[str, str] | None:
    """``(severity, message)`` when a box is wholly (error) or partly (warning, clipped) outside the image."""
    w, h = size
    x0, y0, x1, y1 = box.xyxy
    where = f"box [{x0:.1f}, {y0:.1f}, {x1:.1f}, {y1:.1f}] (xyxy)"
    if x1 <= 0 or y1 <= 0 or x0 >= w or y0 >= h:
        return ERROR, f"{where} lies wholly outside the {w}x{h} image"
    if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
        c = box.clipped(w, h)
        return WARNING, (f"{where} is partly outside the {w}x{h} image; clipped to "
                         f"[{c.x:.1f}, {c.y:.1f}, {c.x + c.width:.1f}, {c.y + c.height:.1f}]")
    return None


class _BySeverity:
    """``errors`` and ``warnings`` of a ``problems`` list."""

    problems: list[Problem]

    @property
    def errors(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == ERROR]

    @property
    def warnings(self) -> list[Problem]:
        return [p for p in self.problems if p.severity == WARNING]


@dataclass
class FileCheck(_BySeverity):
    """One split file's parsed lines (each with its problems) and image sizes."""

    path: Path
    lines: list[ParsedLine] = field(default_factory=list)
    image_sizes: dict[str, tuple[int, int]] = field(default_factory=dict)  # image_file → (W, H)
    file_problems: list[Problem] = field(default_factory=list)             # about the whole file (line 0)

    @property
    def problems(self) -> list[Problem]:
        return self.file_problems + [p for parsed in self.lines for p in parsed.problems]


def check_split_file(path: str | Path, image_dir: str | Path, decode_images: bool = True,
                     image_cache: dict[Path, tuple[tuple[int, int] | None, str | None]] | None = None,
                     check_images: bool = True, workers: int | None = None) -> FileCheck:
    """Parse every line and check every image and box of one jsonl file; never stops at the first problem.

    ``image_cache`` (path → ``probe_image`` result) lets several files share one look at each image.
    ``check_images=False`` skips the image checks (the validator does so when ``image_file/`` is missing and
    reports that once instead of once per line). Images are decoded by ``workers`` threads (PIL releases the
    GIL while decoding; default: the CPU count, at most 8). Raises ``OSError`` only when the file cannot be read.
    """
    path, image_dir = Path(path), Path(image_dir)
    cache = {} if image_cache is None else image_cache
    check = FileCheck(path=path, lines=list(iter_parsed_lines(path, image_dir)))
    if not check.lines:
        check.file_problems.append(Problem(str(path), 0, FILE_FIELD, "empty split: the file holds no records "
                                           "(every split needs at least one image)"))
    first_line: dict[str, int] = {}  # within-file duplicates
    for parsed in check.lines:
        name = parsed.image_file
        if name is not None and name in first_line:
            parsed.error("image_file", f"duplicate image_file {name!r}: already on line {first_line[name]}")
        elif name is not None:
            first_line[name] = parsed.line
    if not check_images:
        return check
    todo = sorted({image_dir / p.image_file for p in check.lines if p.image_file is not None} - set(cache))
    n_workers = max(1, min(workers or os.cpu_count() or 1, 8, len(todo) or 1))
    with ThreadPoolExecutor(max_workers=n_workers) as pool:
        cache.update(zip(todo, pool.map(lambda p: probe_image(p, decode=decode_images), todo)))
    for parsed in check.lines:
        if parsed.image_file is None:
            continue
        size, reason = cache[image_dir / parsed.image_file]
        if reason is not None:
            parsed.error("image_file", reason)
            continue
        check.image_sizes[parsed.image_file] = size  # type: ignore[assignment]
        for index, box in parsed.boxes:
            found = box_bounds_problem(box, size)  # type: ignore[arg-type]
            if found is not None:
                parsed.problems.append(Problem(parsed.file, parsed.line, f"objects[{index}].bbox", found[1],
                                               found[0]))
    return check


def mark_cross_split_duplicates(check: FileCheck, seen: dict[str, tuple[str, int]]) -> None:
    """Flag lines whose image is already in another split file, then add this file's images to ``seen``.

    ``seen`` maps image_file → (file name, line) of its first appearance. An image in two splits of one language
    leaks test images into training. (en and ja files annotate the same images; that is not a duplicate.)
    """
    for parsed in check.lines:
        name = parsed.image_file
        if name is None:
            continue
        if name in seen and seen[name][0] != check.path.name:
            other, line = seen[name]
            parsed.error("image_file", f"image_file {name!r} is also in {other} line {line}: an image must be in "
                                       f"one split only")
        else:
            seen.setdefault(name, (check.path.name, parsed.line))


def first_lines(path: Path) -> dict[str, tuple[str, int]]:
    """image_file → (file name, first line) of a split file; lines that do not parse are left to its own check."""
    seen: dict[str, tuple[str, int]] = {}
    for parsed in iter_parsed_lines(path):
        if parsed.image_file is not None:
            seen.setdefault(parsed.image_file, (path.name, parsed.line))
    return seen


@dataclass
class ValidationReport(_BySeverity):
    """All problems of a dataset folder, in file and line order, plus what was checked."""

    data_dir: str
    problems: list[Problem] = field(default_factory=list)
    files: int = 0
    lines: int = 0
    images: int = 0
    objects: int = 0
    instructions: int = 0


    @property
    def ok(self) -> bool:
        return not self.errors

    def summary(self) -> str:
        return (f"checked {self.files} files, {self.lines} lines, {self.images} images, {self.objects} objects, "
                f"{self.instructions} instructions in {self.data_dir}: "
                f"{len(self.errors)} errors, {len(self.warnings)} warnings")


def validate_dataset(data_dir: str | Path, langs: tuple[str, ...] = ("en",),
                     decode_images: bool = True) -> ValidationReport:
    """Check ``<lang>.{train,validation}.jsonl`` and their images under ``data_dir/image_file/``.

    Never stops at the first problem. Raises nothing for bad data; every problem is in the report.
    """
    data_dir = Path(data_dir)
    report = ValidationReport(data_dir=str(data_dir))
    if not data_dir.is_dir():
        what = "not found" if not data_dir.exists() else "not a directory"
        expected = ", ".join(str(split_path(data_dir, s, lang)) for lang in langs if lang in LANGS for s in SPLITS)
        report.problems.append(Problem(str(data_dir), 0, FILE_FIELD, f"dataset directory {what}: expected "
                                       f"{expected} and the images under {data_dir / IMAGE_DIR}/"))
        return report
    image_dir = data_dir / IMAGE_DIR
    check_images = image_dir.is_dir()
    if not check_images:
        report.problems.append(Problem(str(image_dir), 0, FILE_FIELD,
                                       f"image folder not found: expected the images under {image_dir}/ "
                                       f"(no image or box-bounds checks were possible)"))
    cache: dict[Path, tuple[tuple[int, int] | None, str | None]] = {}
    for lang in langs:
        if lang not in LANGS:
            report.problems.append(Problem(str(data_dir), 0, FILE_FIELD,
                                           f"unknown language {lang!r}; choose from {LANGS}"))
            continue
        seen: dict[str, tuple[str, int]] = {}  # image_file → (file name, line) of its first appearance
        for split in SPLITS:
            path = split_path(data_dir, split, lang)
            if not path.is_file():
                report.problems.append(missing_file_problem(path))
                continue
            try:
                check = check_split_file(path, image_dir, decode_images, cache, check_images=check_images)
            except OSError as err:
                if err.errno in (errno.ENOSPC, errno.EDQUOT, errno.EIO):
                    raise      # the machine's fault, not bad input: the CLI exits 3
                report.problems.append(Problem(str(path), 0, FILE_FIELD,
                                               f"cannot read the file: {err.strerror or err}"))
                continue
            report.files += 1
            mark_cross_split_duplicates(check, seen)
            for parsed in check.lines:
                report.lines += 1
                report.objects += parsed.n_objects
                report.instructions += parsed.n_instructions
            report.problems.extend(check.problems)
    report.images = len(cache)
    return report


def _write_line(out: TextIO, text: str) -> None:
    """Write one line, falling back to escapes when the stream cannot encode it (never raises)."""
    try:
        out.write(text + "\n")
    except UnicodeEncodeError:
        out.write(text.encode("ascii", "backslashreplace").decode("ascii") + "\n")


def validate_command(data_dir: str, out: TextIO | None = None, langs: tuple[str, ...] = ("en",)) -> int:
    """``crt data validate DIR``: print every problem as ``error: FILE:LINE: field 'FIELD': message`` (or
    ``warning: ...``), then a summary; return 0 without errors, 2 otherwise. Never raises for any input.

    ``out`` defaults to ``sys.stdout`` at call time (so captured streams work).
    """
    out = sys.stdout if out is None else out
    try:
        report = validate_dataset(data_dir, (langs,) if isinstance(langs, str) else tuple(langs))
        for p in report.problems:
            _write_line(out, f"{p.severity}: {p}")
        _write_line(out, report.summary())
        return 0 if report.ok else 2
    except Exception as err:  # the contract: a report and exit 2, never a traceback
        try:
            _write_line(out, f"error: {data_dir}:0: field '{FILE_FIELD}': the validator could not finish: "
                             f"{type(err).__name__}: {err}")
        except Exception:
            pass
        return 2
