"""Make sure a profile's dataset is on disk: the synthetic one is generated on first use (deterministic, so a
re-run gives the same bytes); the real PFN-PIC must be placed by the user (``data_scripts/fetch_pfn_pic.py``)."""
from __future__ import annotations

import json
from pathlib import Path

from crt_core.config import DataConfig
from crt_core.data.ownership import check_generation_target
from crt_core.data.synth import generate_dataset, synth_stamp
from crt_core.errors import InputNotFound
from crt_core.paths import resolve

STAMP = "synthetic_config.json"      # written by synth.generate_dataset (synth.STAMP_FILE) when a folder is complete


class DatasetMissing(InputNotFound):
    pass


def _synth_stamp(cfg: DataConfig, seed: int) -> dict:
    return synth_stamp(cfg, seed)


def ensure_dataset(cfg: DataConfig, seed: int = 0, progress: bool = True) -> Path:
    """The dataset folder for ``cfg``, generating the synthetic data when it is absent or was made with other
    settings. Raises :class:`DatasetMissing` with placement instructions for a missing real dataset.

    Synthetic data is generated only into a folder that is absent, empty or marked as made by the generator
    (:mod:`.ownership`); a folder of someone's data raises :class:`~.ownership.NotOurFolder` and is not touched."""
    root = resolve(cfg.data_root)
    if cfg.source == "pfnpic":
        if not (root / "en.train.jsonl").is_file() or not (root / "en.validation.jsonl").is_file():
            raise DatasetMissing(
                f"{root}: PFN-PIC not found (expected en.train.jsonl, en.validation.jsonl and image_file/). "
                f"Run `python data_scripts/fetch_pfn_pic.py --out {root}` online, or download dataset-main.zip "
                "from figshare article 23675100 and unpack its dataset/ folder there; then `crt data validate`.")
        return root
    if cfg.source != "synthetic":
        raise ValueError(f"data.source must be 'synthetic' or 'pfnpic', got {cfg.source!r}")
    stamp = _synth_stamp(cfg, seed)
    stamp_file = root / STAMP
    if stamp_file.is_file():
        try:
            if json.loads(stamp_file.read_text(encoding="utf-8")) == stamp:
                return root
        except (json.JSONDecodeError, UnicodeDecodeError):
            pass

    check_generation_target(root)
    generate_dataset(root, cfg, seed=seed, progress=progress)     # writes the stamp last
    return root
