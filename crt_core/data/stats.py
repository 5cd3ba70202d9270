"""Dataset statistics for any PFN-PIC-format data, and the real dataset's published counts beside them.

:func:`dataset_statistics` needs only the PFN-PIC fields. The share of instructions with a spatial referring
expression comes from the synthetic generator's metadata when every object carries it
(``spatial_source = "synthetic metadata"``), else from :data:`SPATIAL_PATTERN`, a regex heuristic
(``spatial_source = "regex heuristic"``) that looks for relational and ordinal words: next to, near, beside, by
the, close to, left/right of, above, below, behind, in front of, between, leftmost/rightmost/..., "the left
one", "on the left/right", "at the top/bottom" and "the one ...". It ignores plain bin names ("in the top left
box"), because in a sentence it cannot tell the source bin from the destination, so it undercounts
disambiguation by the source bin.
"""
from __future__ import annotations

import math
import re
from collections import Counter
from typing import Any

import pandas as pd

from crt_core.data.records import DEST_CODES, Scene
from crt_core.data.vocab import tokenize

SPATIAL_PATTERN = re.compile(
    r"\b(next to|near|nearest|beside|besides|close to|closest to|by the|left of|right of|above|below|behind|"
    r"in front of|between|leftmost|rightmost|topmost|uppermost|bottommost|lowest|middle|"
    r"(left|right|upper|lower|top|bottom) one|on the (far )?(left|right)\b(?! (box|bin|container|corner|side))|"
    r"at the (top|bottom)\b(?![ -](left|right))|the one)\b")

# The real PFN-PIC's published numbers (docs/design.md §2).
PUBLISHED_COUNTS: dict[str, Any] = {
    "paper": {  # Kambara & Sugiura 2021, section V-A
        "train_samples": 81087, "valid_samples": 8774,
        "test_images": 20, "test_targets": 352, "test_instructions": 898,
    },
    "readme": {  # the official PFN-PIC README
        "en.train": {"images": 1060, "objects": 25500, "instructions": 71701},
        "en.validation": {"images": 20, "objects": 353, "instructions": 898},
    },
    "maintainer": {  # a maintainer's later note on the README's count
        "en.train": {"instructions": 89820},
    },
    "paper_total": {  # Kambara & Sugiura 2021, section V-A: the whole of PFN-PIC
        "images": 1180, "objects": 25900, "instructions": 91590,
    },
}
UNKNOWN = "unknown"     # a quantity the source does not give (tables never show a blank or None)

# What each column of :func:`statistics_table` counts (``crt data stats`` prints these above the table); the
# numbers come from PUBLISHED_COUNTS.
_R, _P, _T = PUBLISHED_COUNTS["readme"], PUBLISHED_COUNTS["paper"], PUBLISHED_COUNTS["paper_total"]
_M = PUBLISHED_COUNTS["maintainer"]["en.train"]["instructions"]
COLUMN_SOURCES: dict[str, str] = {
    "ours <file>": "this folder's en.train.jsonl, en.validation.jsonl and both together ('ours all'), counted here",
    **{f"README {f}": ("the counts the official PFN-PIC README gives for its {f}.jsonl ({images:,} images, "
                       "{objects:,} objects, {instructions:,} instructions)").format(f=f, **_R[f])
       for f in ("en.train", "en.validation")},
    "paper en.train (train+valid)": (f"the paper's training and validation samples together ({_P['train_samples']:,} "
                                     f"+ {_P['valid_samples']:,}), which it splits from en.train"),
    "paper en.validation (test)": (f"the paper's test set ({_P['test_images']} images, {_P['test_targets']} "
                                   f"targets, {_P['test_instructions']} instructions)"),
    "maintainer en.train": (f"a PFN-PIC maintainer's later correction of the README's count: en.train holds "
                            f"{_M:,} instructions, not {_R['en.train']['instructions']:,} (closer to the paper's "
                            f"{_P['train_samples'] + _P['valid_samples']:,}); only that count is given"),
    "paper PFN-PIC (all)": (f"the paper's totals for the whole dataset ({_T['images']:,} images, {_T['objects']:,} "
                            f"objects, {_T['instructions']:,} instructions)"),
}


def column_sources_text(prefix: str = "# ") -> str:
    """:data:`COLUMN_SOURCES` as lines, e.g. the header of ``crt data stats``; "unknown": a source gives no number."""
    lines = [f"{prefix}{name}: {what}" for name, what in COLUMN_SOURCES.items()]
    return "\n".join([*lines, f"{prefix}{UNKNOWN}: the source does not give that number"])


def has_synthetic_metadata(scenes: list[Scene]) -> bool:
    """True when every object carries per-instruction ``"synthetic"`` metadata."""
    objs = [o for s in scenes for o in s.objects]
    return bool(objs) and all(
        isinstance(o.extra.get("synthetic"), dict)
        and len(o.extra["synthetic"].get("instructions", [])) == len(o.instructions) for o in objs)


def is_spatial(sentence: str) -> bool:
    """The regex heuristic: does the sentence use a relational or ordinal spatial expression?"""
    return SPATIAL_PATTERN.search(sentence.lower()) is not None


def dataset_statistics(scenes: list[Scene]) -> dict[str, Any]:
    """Counts and lengths of a list of scenes (one split or several)."""
    objects = [o for s in scenes for o in s.objects]
    sentences = [t for o in objects for t in o.instructions]
    lengths = [len(tokenize(t)) for t in sentences]
    vocab = Counter(tok for t in sentences for tok in tokenize(t))
    ranked = sorted(lengths)
    per_image = [len(s.objects) for s in scenes]
    out: dict[str, Any] = {
        "images": len(scenes),
        "objects": len(objects),
        "instructions": len(sentences),
        "objects_per_image": round(len(objects) / len(scenes), 3) if scenes else 0.0,
        "objects_per_image_min": min(per_image, default=0),
        "objects_per_image_max": max(per_image, default=0),
        "instructions_per_object": round(len(sentences) / len(objects), 3) if objects else 0.0,
        "vocabulary_size": len(vocab),
        "hapax_share": round(sum(c == 1 for c in vocab.values()) / len(vocab), 4) if vocab else 0.0,
        "mean_length": round(sum(lengths) / len(lengths), 3) if lengths else 0.0,
        "p90_length": float(ranked[min(len(ranked) - 1, int(math.ceil(0.9 * len(ranked))) - 1)]) if ranked else 0.0,
        "max_length": max(lengths, default=0),
        "min_length": min(lengths, default=0),
        "dest_boxes": {c: sum(o.dest_box == c for o in objects) for c in DEST_CODES},
    }
    if has_synthetic_metadata(scenes):
        metas = [m for o in objects for m in o.extra["synthetic"]["instructions"]]
        syn = [o.extra["synthetic"] for o in objects]
        out["spatial_source"] = "synthetic metadata"
        out["spatial_share"] = round(sum(m.get("spatial") is not None for m in metas) / len(metas), 4)
        amb = [m for o in objects if o.extra["synthetic"].get("ambiguous") for m in o.extra["synthetic"]["instructions"]]
        out["ambiguous_share"] = round(sum(bool(m.get("ambiguous")) for m in syn) / len(syn), 4)
        out["ambiguous_spatial_share"] = round(sum(m.get("spatial") is not None for m in amb) / len(amb), 4) \
            if amb else UNKNOWN
        out["ambiguous_correct_spatial_share"] = round(sum(
            m.get("spatial") is not None and "wrong_spatial" not in m.get("noise", []) for m in amb) / len(amb), 4) \
            if amb else UNKNOWN
        noise = Counter(n for m in metas for n in m.get("noise", []))
        out["synthetic"] = {
            "ambiguous_share": round(sum(bool(m.get("ambiguous")) for m in syn) / len(syn), 4),
            "categories": len({m.get("category") for m in syn}),
            "colours": len({c for m in syn for c in m.get("colours", [])}),
            "two_tone_share": round(sum(len(m.get("colours", [])) > 1 for m in syn) / len(syn), 4),
            "source_location_share": round(sum(bool(m.get("source_location")) for m in metas) / len(metas), 4),
            "spatial_kinds": dict(sorted(Counter(m["spatial"] for m in metas if m.get("spatial")).items())),
            "styles": dict(sorted(Counter(m.get("style") for m in metas).items())),
            "noise_counts": dict(sorted(noise.items())),
            "noise_rates": {k: round(v / len(metas), 4) for k, v in sorted(noise.items())},
            "descriptions": dict(sorted(Counter(str(m.get("description")) for m in metas).items())),
            "unique_share": round(sum(bool(m.get("unique")) for m in metas) / len(metas), 4),
            "patterned_share": round(sum(m.get("pattern") is not None for m in syn) / len(syn), 4),
            "shiny_share": round(sum(bool(m.get("shiny")) for m in syn) / len(syn), 4),
        }
    else:
        out["spatial_source"] = "regex heuristic"
        out["spatial_share"] = round(sum(map(is_spatial, sentences)) / len(sentences), 4) if sentences else 0.0
        out["ambiguous_share"] = out["ambiguous_spatial_share"] = out["ambiguous_correct_spatial_share"] = UNKNOWN
    return out


_ROWS = ("images", "objects", "instructions", "instructions_per_object", "objects_per_image", "vocabulary_size",
         "hapax_share", "mean_length", "p90_length", "max_length", "ambiguous_share", "spatial_share",
         "ambiguous_spatial_share", "ambiguous_correct_spatial_share")


def statistics_table(ours: dict[str, Any]) -> pd.DataFrame:
    """Our statistics beside the published PFN-PIC counts.

    ``ours`` is either one :func:`dataset_statistics` result or a mapping ``{split name: result}`` (for example
    ``{"en.train": ..., "en.validation": ...}``). Rows are quantities, columns the sources; a blank is a number
    that source does not give.
    """
    columns: dict[str, dict[str, Any]] = {}
    if "images" in ours:
        columns["ours"] = ours
    else:
        for name, st in ours.items():
            if not isinstance(st, dict) or "images" not in st:
                continue
            columns[f"ours {name}"] = st
    if not columns:
        raise ValueError("statistics_table: expected dataset_statistics output or a mapping of split -> output")
    table: dict[str, dict[str, Any]] = {}
    for name, st in columns.items():
        table[name] = {r: st.get(r) for r in _ROWS}
    readme = PUBLISHED_COUNTS["readme"]
    for split in ("en.train", "en.validation"):
        r = readme[split]
        table[f"README {split}"] = {"images": r["images"], "objects": r["objects"],
                                    "instructions": r["instructions"],
                                    "instructions_per_object": round(r["instructions"] / r["objects"], 3),
                                    "objects_per_image": round(r["objects"] / r["images"], 3)}
    paper = PUBLISHED_COUNTS["paper"]
    table["paper en.train (train+valid)"] = {"instructions": paper["train_samples"] + paper["valid_samples"]}
    table["paper en.validation (test)"] = {"images": paper["test_images"], "objects": paper["test_targets"],
                                           "instructions": paper["test_instructions"],
                                           "instructions_per_object": round(
                                               paper["test_instructions"] / paper["test_targets"], 3),
                                           "objects_per_image": round(paper["test_targets"] / paper["test_images"], 3)}
    table["maintainer en.train"] = {"instructions": PUBLISHED_COUNTS["maintainer"]["en.train"]["instructions"]}
    total = PUBLISHED_COUNTS["paper_total"]
    table["paper PFN-PIC (all)"] = {**total, "instructions_per_object": round(total["instructions"] / total["objects"], 3),
                                    "objects_per_image": round(total["objects"] / total["images"], 3)}
    frame = pd.DataFrame({name: pd.Series([UNKNOWN if col.get(r) is None else col.get(r) for r in _ROWS],
                                          index=list(_ROWS), dtype=object)
                          for name, col in table.items()})
    frame.index.name = "quantity"
    return frame
