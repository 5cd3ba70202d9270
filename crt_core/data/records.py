"""Typed records for PFN-PIC scenes.

The on-disk format (one JSON line per image) is the official PFN-PIC release's, see docs/design.md §2::

    {"image_file": "1.png", "pcd_file": "1.pcd",
     "objects": [{"dest_box": "tl",
                  "bbox": {"x": 649.7, "y": 654.0, "width": 171.2, "height": 235.9},
                  "instructions": ["pick up the green sachet and put it in the upper left box", ...]}]}

Boxes are float pixels, ``x, y`` is the top-left corner. Keys we do not know (for example the synthetic
generator's ``"synthetic"`` metadata) are kept in ``extra`` and never needed.
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

DEST_CODES: tuple[str, ...] = ("tl", "tr", "bl", "br")
DEST_NAMES: dict[str, str] = {"tl": "top left", "tr": "top right", "bl": "bottom left", "br": "bottom right"}


@dataclass(frozen=True)
class BBox:
    """A pixel box, top-left corner plus size, exactly as PFN-PIC stores it."""

    x: float
    y: float
    width: float
    height: float

    @property
    def xyxy(self) -> tuple[float, float, float, float]:
        return (self.x, self.y, self.x + self.width, self.y + self.height)

    @property
    def center(self) -> tuple[float, float]:
        return (self.x + self.width / 2.0, self.y + self.height / 2.0)

    def normalised(self, image_w: float, image_h: float) -> tuple[float, float, float, float]:
        """x_G = [xmin/W, ymin/H, xmax/W, ymax/H] (paper, section IV-A)."""
        x0, y0, x1, y1 = self.xyxy
        return (x0 / image_w, y0 / image_h, x1 / image_w, y1 / image_h)

    def clipped(self, image_w: float, image_h: float) -> "BBox":
        x0, y0, x1, y1 = self.xyxy
        x0, y0 = max(0.0, x0), max(0.0, y0)
        x1, y1 = min(float(image_w), x1), min(float(image_h), y1)
        return BBox(x0, y0, x1 - x0, y1 - y0)

    def to_json(self) -> dict[str, float]:
        return {"x": self.x, "y": self.y, "width": self.width, "height": self.height}


@dataclass
class SceneObject:
    """One annotated target object: its box, its destination bin and its instructions."""

    bbox: BBox
    dest_box: str
    instructions: list[str]
    extra: dict[str, Any] = field(default_factory=dict)

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"dest_box": self.dest_box, "bbox": self.bbox.to_json(),
                               "instructions": list(self.instructions)}
        out.update(self.extra)
        return out


@dataclass
class Scene:
    """One image with all its annotated objects. ``source``/``line`` say where it was read from."""

    image_file: str
    objects: list[SceneObject]
    pcd_file: str | None = None
    image_path: str | None = None
    source: str | None = None
    line: int | None = None
    extra: dict[str, Any] = field(default_factory=dict)

    @property
    def image_id(self) -> str:
        return self.image_file.rsplit(".", 1)[0]

    def to_json(self) -> dict[str, Any]:
        out: dict[str, Any] = {"image_file": self.image_file}
        if self.pcd_file is not None:
            out["pcd_file"] = self.pcd_file
        out["objects"] = [o.to_json() for o in self.objects]
        out.update(self.extra)
        return out


@dataclass(frozen=True)
class Sample:
    """The unit of training: (image, target object, one instruction)."""

    image_file: str
    object_index: int
    instruction_index: int

    @property
    def ref_key(self) -> str:
        """References are grouped per (image, object) for scoring."""
        return ref_key(self.image_file, self.object_index)


def ref_key(image_file: str, object_index: int) -> str:
    """The id of one (image, object): metrics compare one sentence per key with all its instructions."""
    return f"{image_file}#{object_index}"
