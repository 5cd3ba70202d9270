"""The training path into a PFN-PIC folder: read a split *and* check every image and box, raising on any error.

Layers, bottom to top: ``records.py`` (typed records) → ``pfnpic.py`` (the jsonl parser) → ``validate.py`` (every
problem of a folder, images included) → this module (the loader that training, the splits and the analyses use).
"""
from __future__ import annotations

import errno
import warnings
from pathlib import Path

from crt_core.data.pfnpic import (FILE_FIELD, IMAGE_DIR, SPLITS, DataError, DataWarning, warn_all,
                                  missing_file_problem, split_path)
from crt_core.data.records import Scene
from crt_core.data.validate import check_split_file, first_lines, mark_cross_split_duplicates


def load_scenes(data_dir: str | Path, name: str, clip_partial: bool = True, lang: str = "en",
                decode_images: bool = True) -> list[Scene]:
    """The training path: read a split, check every image and box, raise :class:`DataError` on any error.

    Also an error: an image that the other split file of the same language holds too.

    Boxes partly outside their image are clipped to it when ``clip_partial`` (kept as they are otherwise) and
    reported with one :class:`DataWarning`. The error raised is the first one; its message says how many more
    there are (``crt data validate DIR`` lists them all).
    """
    path = split_path(data_dir, name, lang)
    if not path.is_file():
        raise missing_file_problem(path).to_error()
    other = split_path(data_dir, SPLITS[1 - SPLITS.index(name)], lang)
    try:
        check = check_split_file(path, Path(data_dir) / IMAGE_DIR, decode_images=decode_images)
        if other.is_file():  # an image in both splits would leak test images into training
            mark_cross_split_duplicates(check, first_lines(other))
    except OSError as err:
        if err.errno in (errno.ENOSPC, errno.EDQUOT, errno.EIO):
            raise      # the machine's fault (disk full, I/O error), not bad input: the CLI exits 3
        raise DataError(getattr(err, "filename", None) or path, 0, FILE_FIELD,
                        f"cannot read the file: {err.strerror or err}") from None
    errors = check.errors
    if errors:
        first = errors[0]
        more = f" (and {len(errors) - 1} more errors; `crt data validate {data_dir}` lists them all)" \
            if len(errors) > 1 else ""
        raise DataError(first.file, first.line, first.field, first.message + more)
    clipped = [p for p in check.warnings if p.field.endswith(".bbox")]  # box_bounds_problem's warnings
    others = [p for p in check.warnings if p not in clipped]
    warn_all(others)
    if clipped:
        action = "clipped them to the image" if clip_partial else "kept them unclipped (clip_partial=False)"
        warnings.warn(f"{path}: {len(clipped)} boxes partly outside their image; {action}; first: {clipped[0]}",
                      DataWarning, stacklevel=2)
    scenes = [p.scene for p in check.lines if p.scene is not None]
    if clip_partial:
        for scene in scenes:
            w, h = check.image_sizes[scene.image_file]
            for obj in scene.objects:
                x0, y0, x1, y1 = obj.bbox.xyxy
                if x0 < 0 or y0 < 0 or x1 > w or y1 > h:
                    obj.bbox = obj.bbox.clipped(w, h)
    return scenes
