"""PFN-PIC data: typed records, the reader and validator, the synthetic generator, splits and vocabulary."""
from crt_core.data.records import DEST_CODES, DEST_NAMES, BBox, Sample, Scene, SceneObject, ref_key

__all__ = ["DEST_CODES", "DEST_NAMES", "BBox", "Sample", "Scene", "SceneObject", "ref_key"]
