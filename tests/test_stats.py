"""Dataset statistics: generic counts, the spatial-expression share (metadata or heuristic), published numbers."""
from __future__ import annotations

import json
from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest

from crt_core.config import get_profile
from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.data.stats import PUBLISHED_COUNTS, dataset_statistics, is_spatial, statistics_table

BOX = BBox(1.0, 2.0, 3.0, 4.0)


def _scenes() -> list[Scene]:
    a = SceneObject(BOX, "tl", ["Move the red can to the upper left box.", "put the can next to the ball in the tl"])
    b = SceneObject(BOX, "br", ["pick up the leftmost green sachet and put it in the lower right box"])
    c = SceneObject(BOX, "tr", ["it's the one on the left", "move it", "grab the blue cup"])
    return [Scene("1.png", [a, b]), Scene("2.png", [c])]


def test_counts_lengths_and_vocabulary() -> None:
    st = dataset_statistics(_scenes())
    assert (st["images"], st["objects"], st["instructions"]) == (2, 3, 6)
    assert st["instructions_per_object"] == 2.0 and st["objects_per_image"] == 1.5
    assert (st["objects_per_image_min"], st["objects_per_image_max"]) == (1, 2)
    # PTB-style tokens: "Move the red can to the upper left box." -> 9 tokens; "it's ..." -> it 's the one on the left
    lengths = [9, 10, 14, 7, 2, 4]
    assert st["max_length"] == 14 and st["min_length"] == 2
    assert st["mean_length"] == pytest.approx(sum(lengths) / 6, abs=1e-3)
    words = {w for s in ["move the red can to the upper left box", "put the can next to the ball in the tl",
                         "pick up the leftmost green sachet and put it in the lower right box",
                         "it 's the one on the left", "move it", "grab the blue cup"] for w in s.split()}
    assert st["vocabulary_size"] == len(words)
    assert st["dest_boxes"] == {"tl": 1, "tr": 1, "bl": 0, "br": 1}


def test_spatial_share_by_regex_heuristic() -> None:
    st = dataset_statistics(_scenes())
    assert st["spatial_source"] == "regex heuristic"
    assert st["spatial_share"] == pytest.approx(3 / 6, abs=1e-4)        # next to, leftmost, the one on the left
    assert "synthetic" not in st
    assert is_spatial("move the red can to the right of the yellow bottle to the top left box")
    assert is_spatial("the upper one in the bottom right box")
    assert not is_spatial("move the red can in the top left box to the bottom right box")   # bin names only
    assert not is_spatial("put it in the box on the left side")


def test_spatial_share_from_synthetic_metadata(smoke_dataset: Path) -> None:
    from crt_core.data.pfnpic import read_jsonl

    scenes = read_jsonl(smoke_dataset / "en.train.jsonl")
    st = dataset_statistics(scenes)
    assert st["spatial_source"] == "synthetic metadata"
    metas = [m for s in scenes for o in s.objects for m in o.extra["synthetic"]["instructions"]]
    assert st["spatial_share"] == pytest.approx(sum(m["spatial"] is not None for m in metas) / len(metas), abs=1e-4)
    assert 0.1 < st["spatial_share"] < 0.6
    assert st["images"] == get_profile("smoke").data.train_images
    syn = st["synthetic"]
    assert syn["categories"] >= 12 and syn["colours"] >= 10 and 0.1 < syn["ambiguous_share"] < 0.5
    assert set(syn["spatial_kinds"]) <= {"bin", "position", "extreme", "neighbour"}
    # stripping the metadata falls back to the heuristic, which sees the relational/ordinal ones
    bare = [replace(s, objects=[replace(o, extra={}) for o in s.objects]) for s in scenes]
    st2 = dataset_statistics(bare)
    assert st2["spatial_source"] == "regex heuristic" and 0 < st2["spatial_share"] <= st["spatial_share"] + 0.05


def test_published_counts() -> None:
    assert PUBLISHED_COUNTS["paper"]["train_samples"] == 81087
    assert PUBLISHED_COUNTS["paper"]["valid_samples"] == 8774
    assert PUBLISHED_COUNTS["paper"]["test_instructions"] == 898
    assert PUBLISHED_COUNTS["paper"]["test_targets"] == 352 and PUBLISHED_COUNTS["paper"]["test_images"] == 20
    assert PUBLISHED_COUNTS["readme"]["en.train"] == {"images": 1060, "objects": 25500, "instructions": 71701}
    assert PUBLISHED_COUNTS["readme"]["en.validation"] == {"images": 20, "objects": 353, "instructions": 898}
    assert PUBLISHED_COUNTS["maintainer"]["en.train"]["instructions"] == 89820


def test_statistics_table() -> None:
    st = dataset_statistics(_scenes())
    one = statistics_table(st)
    assert isinstance(one, pd.DataFrame) and one.columns[0] == "ours"
    assert one.loc["instructions", "ours"] == 6 and one.loc["instructions", "README en.train"] == 71701
    assert one.loc["objects", "paper en.validation (test)"] == 352
    assert one.loc["instructions", "maintainer en.train"] == 89820
    assert one.loc["instructions", "paper en.train (train+valid)"] == 81087 + 8774
    assert one.loc["vocabulary_size", "README en.train"] == "unknown"
    assert one.loc["objects", "paper PFN-PIC (all)"] == 25900 and not one.isna().any().any()
    both = statistics_table({"en.train": st, "en.validation": st, "generator": {"seed": 0}})
    assert list(both.columns[:2]) == ["ours en.train", "ours en.validation"]
    with pytest.raises(ValueError):
        statistics_table({"generator": {"seed": 0}})


def test_crt_data_stats_reports_each_file_beside_the_whole(smoke_dataset, capsys):
    """The issue's yardstick is en.train alone (word types, share seen once): the command shows it per file."""
    from crt_core.cli import main

    assert main(["data", "stats", str(smoke_dataset), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) == {"en.train", "en.validation", "all"}
    assert out["en.train"]["images"] + out["en.validation"]["images"] == out["all"]["images"]
    assert out["all"]["vocabulary_size"] >= out["en.train"]["vocabulary_size"]
