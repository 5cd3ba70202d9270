"""The four destination bins.

The destination region x_dest is the bin's box (docs/design.md §5). By default the bins are the four quadrants of
the *bin area*, which is the whole image unless the dataset says otherwise. A dataset may override it with an
optional ``bins.json`` beside its jsonl files, either ``{"bin_area": [x0, y0, x1, y1]}`` in pixels or
``{"bins": {"tl": {"x":..,"y":..,"width":..,"height":..}, ...}}``. The synthetic generator writes one; the
real PFN-PIC needs none.
"""
from __future__ import annotations

import json
from pathlib import Path

from crt_core.data.records import DEST_CODES, BBox
from crt_core.errors import UserError

BINS_FILE = "bins.json"


class BinLayoutError(UserError):
    pass


def quadrant_bins(x0: float, y0: float, x1: float, y1: float) -> dict[str, BBox]:
    """Split the bin area into tl/tr/bl/br quadrants."""
    if not (x1 > x0 and y1 > y0):
        raise BinLayoutError(f"bin area must have positive size, got {[x0, y0, x1, y1]}")
    mx, my = (x0 + x1) / 2.0, (y0 + y1) / 2.0
    return {
        "tl": BBox(x0, y0, mx - x0, my - y0),
        "tr": BBox(mx, y0, x1 - mx, my - y0),
        "bl": BBox(x0, my, mx - x0, y1 - my),
        "br": BBox(mx, my, x1 - mx, y1 - my),
    }


def load_bin_layout(data_dir: str | Path, image_w: float, image_h: float) -> dict[str, BBox]:
    """The bin boxes of a dataset: ``bins.json`` when present, otherwise the image's quadrants."""
    path = Path(data_dir) / BINS_FILE
    if not path.exists():
        return quadrant_bins(0.0, 0.0, float(image_w), float(image_h))
    try:
        spec = json.loads(path.read_text(encoding="utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise BinLayoutError(f"{path}: line 1: not valid JSON ({err})") from None
    if "bins" in spec:
        try:
            return {code: BBox(**{k: float(spec["bins"][code][k]) for k in ("x", "y", "width", "height")})
                    for code in DEST_CODES}
        except (KeyError, TypeError, ValueError) as err:
            raise BinLayoutError(f"{path}: line 1: field 'bins': needs tl/tr/bl/br boxes ({err})") from None
    if "bin_area" in spec:
        area = spec["bin_area"]
        if not (isinstance(area, list) and len(area) == 4):
            raise BinLayoutError(f"{path}: line 1: field 'bin_area': expected [x0, y0, x1, y1]")
        return quadrant_bins(*map(float, area))
    raise BinLayoutError(f"{path}: line 1: expected a 'bins' or 'bin_area' field")
