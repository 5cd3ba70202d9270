"""Notebook 04's look-alike story, generated from the disambiguation table's records and the claims rows.

A look-alike target shares its category and colours with another object of its scene (the paper's case for
context, section I). :func:`lookalike_story` says, from every run's ``metrics.json`` (the columns of
:func:`crt_core.report.tables.table_disambiguation.table_disambiguation`), what the faithful CRT (g) does with such
targets: how often its sentences single the target out against the test references, whether its encoder knows a
look-alike is there (the probes), whether it prefers the true direction, what sampling reaches against beam search,
what the SCST fine-tuning does, and how the variant "best" compares, with what that comparison confounds (read
from the runs' ``config.json``), and what removing the context stream does to it (its (f) runs). :func:`checker_credits` says what the identification check
(:mod:`crt_core.evaluation.identification`) credits besides spatial expressions, from its own word lists.
"""
from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from crt_core.data.records import Scene
from crt_core.data.synth_lexicon import PATTERN_WORDS, SHINE_WORDS, SIZE_WORDS
from crt_core.evaluation.diagnostics import has_spatial_expression
from crt_core.evaluation.identification import (DIRECTION_WORDS, PATTERN_OF, RELATION_WORDS, SIZE_OF,
                                                identification_hits)
from crt_core.evaluation.target_check import tokens_of
from crt_core.experiments.run_diagnostics import SAMPLES_PER_OBJECT
from crt_core.report.tables.claims import verdict_phrase
from crt_core.report.tables.claims_record import claim_row
from crt_core.report.prose.takeaways import Takeaways

UNIQUE_ID = "unique id. (look-alikes)"           # the claims rows' metric for identification
THESIS, VARIANT = "CRT (g) above (f)", "[ours] CRT + all the variants above CRT (g)"
VARIANT_THESIS = "[ours] CRT + all the variants (g) above (f)"    # the thesis tested on the variant
CHANCE = 50.0                                      # balanced accuracy of a probe; a two-way direction choice
NEAR = 5.0                                         # points from chance that count as "near chance"
SCST_METHOD, VARIANT_METHOD = "crt+scst", "crt-best"


def _num(x: Any, digits: int = 1) -> str:
    return "n/a" if x is None or not math.isfinite(float(x)) else f"{float(x):.{digits}f}"


def _mean(df: Any, method: str, column: str, condition: str = "g") -> float:
    if df is None or column not in df:
        return float("nan")
    rows = df[(df["method"] == method) & (df["condition"] == condition)][column].dropna()
    return float(rows.mean()) if len(rows) else float("nan")


def _ok(*values: float) -> bool:
    return all(math.isfinite(v) for v in values)


def _compare(a: float, b: float) -> str:
    return "is level with" if abs(a - b) <= 0.05 else ("is above" if a > b else "is below")


def _near_chance(value: float) -> tuple[bool, str]:
    near = abs(value - CHANCE) <= NEAR
    return near, (f"within {NEAR:.0f} points of chance ({CHANCE:.0f})" if near
                  else f"more than {NEAR:.0f} points from chance ({CHANCE:.0f})")


def _examples(weights: Mapping[str, float], n: int = 3) -> str:
    top = sorted(weights, key=weights.get, reverse=True)[:n]
    return ", ".join(f"'{w}'" for w in top)


# ------------------------------------------------------------------------------------------------ what it credits
def credited_words(predictions: Mapping[str, str], scenes: Sequence[Scene]) -> dict[str, int]:
    """Of the look-alike targets whose sentence singles them out (:func:`identification_hits`), how many
    sentences hold a size word, a pattern word, a shine word, or a spatial expression (one sentence may hold
    several); ``"identified"``: how many there are, ``"lookalikes"``: the look-alike targets checked."""
    hits = identification_hits(predictions, scenes)
    found = {"identified": 0, "size": 0, "pattern": 0, "shine": 0, "spatial": 0, "lookalikes": len(hits)}
    for key, hit in hits.items():
        if not hit:
            continue
        words = set(tokens_of(predictions[key]))
        found["identified"] += 1
        found["size"] += bool(words & set(SIZE_OF))
        found["pattern"] += bool(words & set(PATTERN_OF))
        found["shine"] += bool(words & set(SHINE_WORDS))
        found["spatial"] += has_spatial_expression(predictions[key])
    return found


def checker_credits(df: Any, credited: Mapping[str, int] | None = None, seed: int | None = None) -> list[str]:
    """What the identification check credits (from its own word lists), then CRT (g)'s spatial share and
    unique identification on look-alike targets (``df``: the runs) and, given :func:`credited_words` of one of
    its runs (``seed``), which words its identifying sentences use."""
    sizes = {w: v for words in SIZE_WORDS.values() for w, v in words.items() if w in SIZE_OF}
    patterns = {w: v for words in PATTERN_WORDS.values() for w, v in words.items() if w in PATTERN_OF}
    out = [f"The check keeps the scene's objects that fit every word the target phrase says, so besides the three "
           f"spatial expressions (a source bin; a direction word, {len(DIRECTION_WORDS)} of them such as "
           f"{_examples(dict.fromkeys(DIRECTION_WORDS, 1.0))}; a neighbour after one of {len(RELATION_WORDS)} "
           f"relation words such as {_examples(dict.fromkeys(RELATION_WORDS, 1.0))}) it credits the size words "
           f"({len(SIZE_OF)}, such as {_examples(sizes)}), the pattern words ({len(PATTERN_OF)}, such as "
           f"{_examples(patterns)}) and the shine words ({len(SHINE_WORDS)}, such as {_examples(SHINE_WORDS)}) "
           f"that fit the target and not its look-alike."]
    uid, spatial = _mean(df, "crt", "unique_id_share"), _mean(df, "crt", "spatial_share_lookalike")
    if _ok(uid, spatial):
        out.append(f"CRT (g) writes a spatial expression for {_num(spatial)}% of the look-alike targets and singles "
                   f"out {_num(uid)}% of them (mean over seeds)"
                   + ("." if not credited or not credited.get("identified") else
                      f"; of the {credited['identified']} look-alike targets its seed-{seed} run singles out (of "
                      f"{credited['lookalikes']}), the sentence holds a size word for {credited['size']}, a pattern "
                      f"word for {credited['pattern']}, a shine word for {credited['shine']} and a spatial "
                      f"expression for {credited['spatial']} (a sentence may hold several)."))
    return out


# ------------------------------------------------------------------------------------------------ the run configs
def epoch_caps(results_dir: str | Path, df: Any) -> dict[str, list[float]]:
    """{method: the sorted epoch caps (``config.json`` field ``epochs``) of its condition-(g) runs}."""
    out: dict[str, set[float]] = {}
    for _, row in df[df["condition"] == "g"].iterrows():
        path = Path(results_dir) / str(row["run_id"]) / "config.json"
        if not path.is_file():
            continue                                # an SCST row lives inside its source run's folder
        config = json.loads(path.read_text())
        if not isinstance(config.get("epochs"), (int, float)):
            raise ValueError(f"{path}: field 'epochs' is {config.get('epochs')!r}, not a number")
        out.setdefault(str(row["method"]), set()).add(float(config["epochs"]))
    return {m: sorted(v) for m, v in out.items()}


# ------------------------------------------------------------------------------------------------ the story
def lookalike_story(df: Any, claims: Mapping[tuple[str, str], Any], caps: Mapping[str, Sequence[float]]
                    ) -> Takeaways:
    """The closing section of notebook 04 (see the module's docstring). ``df``: every run of the profile
    (``load_results``); ``claims``: the claims rows (:mod:`crt_core.report.tables.claims_record`); ``caps``:
    :func:`epoch_caps`. A sentence whose records are missing is left out, never guessed."""
    g = {c: _mean(df, "crt", c) for c in ("unique_id_share", "spatial_share_lookalike", "spatial_share_other",
                                          "probe_lookalike", "probe_category", "direction_prefers_true",
                                          "sampled_spatial_share_lookalike", "sampled_spatial_share_other",
                                          "sampled_unique_id_any", "CIDEr-D", "best_epoch")}
    ref = float(df["unique_id_reference_share"].dropna().mean()) if "unique_id_reference_share" in df else math.nan
    out = []
    if _ok(ref, g["unique_id_share"]):
        out.append(f"The test references single out {_num(ref)}% of the look-alike targets; CRT (g)'s beam sentences "
                   f"single out {_num(g['unique_id_share'])}%, with a spatial expression for "
                   f"{_num(g['spatial_share_lookalike'])}% of them ({_num(g['spatial_share_other'])}% for the other "
                   f"targets).")
    thesis = claim_row(claims, THESIS, UNIQUE_ID)
    if thesis is not None:
        out.append("The paper's thesis, that context lets CRT single the target out, measured where it must show: "
                   f"{verdict_phrase(thesis)}; without context, (f) singles out "
                   f"{_num(_mean(df, 'crt', 'unique_id_share', 'f'))}%.")
    if _ok(g["probe_lookalike"], g["probe_category"]):
        near, words = _near_chance(g["probe_lookalike"])
        out.append(f"A linear probe on the encoder's target slot tells a scene with a look-alike from one without at "
                   f"{_num(g['probe_lookalike'])}% balanced accuracy, {words}, while the same probe reads the "
                   f"target's category at {_num(g['probe_category'])}% (the positive control): "
                   + ("the positive control is not above the look-alike probe by more than that either, so the "
                      "probes say nothing here." if g["probe_category"] - g["probe_lookalike"] <= NEAR else
                      "the encoder does not carry what the decoder would need to know that a spatial expression is "
                      "called for." if near else "the encoder carries whether a look-alike is there."))
    if _ok(g["direction_prefers_true"]):
        near, words = _near_chance(g["direction_prefers_true"])
        out.append(f"Over the look-alike references that state a direction, CRT (g) finds the true direction more "
                   f"likely than the flipped one for {_num(g['direction_prefers_true'])}%, {words}: "
                   + ("it does not tell its target's side from the other." if near else
                      "it prefers the true side."))
    if _ok(g["sampled_spatial_share_lookalike"], g["sampled_spatial_share_other"], g["sampled_unique_id_any"]):
        out.append(f"Drawing {SAMPLES_PER_OBJECT} sentences per object at temperature 1, the share with a spatial "
                   f"expression for look-alike targets, {_num(g['sampled_spatial_share_lookalike'])}%, "
                   f"{_compare(g['sampled_spatial_share_lookalike'], g['sampled_spatial_share_other'])} the "
                   f"{_num(g['sampled_spatial_share_other'])}% for the others (beam search: "
                   f"{_num(g['spatial_share_lookalike'])}%); at least one draw singles out "
                   f"{_num(g['sampled_unique_id_any'])}% of the look-alike targets, against "
                   f"{_num(g['unique_id_share'])}% for the beam sentence"
                   + (": the model can write such sentences, beam search does not choose them."
                      if g["sampled_unique_id_any"] - g["unique_id_share"] > 0.05 else
                      ": sampling reaches no more than beam search."))
    scst_uid, scst_cider = _mean(df, SCST_METHOD, "unique_id_share"), _mean(df, SCST_METHOD, "CIDEr-D")
    if _ok(scst_uid, g["unique_id_share"], scst_cider, g["CIDEr-D"]):
        change = scst_uid - g["unique_id_share"]
        verb = "raises" if change >= 0.05 else ("cuts" if change <= -0.05 else "leaves")
        span = (f"at {_num(scst_uid)}%" if verb == "leaves"
                else f"from {_num(g['unique_id_share'])}% to {_num(scst_uid)}%")
        out.append(f"Fine-tuning CRT (g) by SCST with a CIDEr-D reward {verb} unique identification of look-alike "
                   f"targets {span} (CIDEr-D {_num(g['CIDEr-D'])} → {_num(scst_cider)}): the reward counts n-gram "
                   f"agreement with the references, not whether the sentence singles the target out.")
    variant = claim_row(claims, VARIANT, UNIQUE_ID)
    v_uid = _mean(df, VARIANT_METHOD, "unique_id_share")
    if variant is not None and _ok(v_uid):
        out.append(f"The variant 'best' (ours, not the paper's) singles out {_num(v_uid)}%, with a spatial "
                   f"expression for {_num(_mean(df, VARIANT_METHOD, 'spatial_share_lookalike'))}% of the look-alike "
                   f"targets and {_num(_mean(df, VARIANT_METHOD, 'spatial_share_other'))}% of the others: "
                   f"{verdict_phrase(variant)}.")
        cv, cg = caps.get(VARIANT_METHOD, []), caps.get("crt", [])
        if len(cv) == 1 and len(cg) == 1 and cv[0] != cg[0]:
            out.append(f"That comparison is confounded: the variant's runs had an epoch cap of {cv[0]:g} against "
                       f"{cg[0]:g} for the faithful CRT (`epochs` in the runs' config.json, {cv[0] / cg[0]:g}× as "
                       f"long), and their best checkpoints lie at epoch "
                       f"{_num(_mean(df, VARIANT_METHOD, 'best_epoch'), 2)} against {_num(g['best_epoch'], 2)} "
                       f"on average, so its added parts and its longer training are not separated.")
        elif len(cv) == 1 and cv == cg:
            out.append(f"Both trained under the same epoch cap ({cv[0]:g}, `epochs` in the runs' config.json).")
    variant_thesis = claim_row(claims, VARIANT_THESIS, UNIQUE_ID)
    vf_uid = _mean(df, VARIANT_METHOD, "unique_id_share", "f")
    if variant_thesis is not None and _ok(vf_uid):
        out.append(f"The thesis tested on the variant, against itself without the context stream (its (f) runs "
                   f"single out {_num(vf_uid)}%): {verdict_phrase(variant_thesis)}.")
    return Takeaways(out or ["No run of this profile has the disambiguation columns."],
                     title="The look-alike story, from the disambiguation table",
                     numbers={"crt": g, "references": ref, "scst": scst_uid, "variant": v_uid})
