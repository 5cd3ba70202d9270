"""The rows that see no target, marked wherever their numbers appear (README results table, Tables II and III).

SAT (the whole image's grid), ORT (the context regions) and CRT under the conditions without the target stream
x_targ ((a), (b), (d); Table III) are not told which object to move. By design, and faithful to the paper, they
can only say what fits every object of a scene, so on this corpus they collapse to one or a few sentences: their
scores say what a sentence that ignores the object earns, as the constant-sentence calibration row
(:mod:`crt_core.experiments.calibration`) does. Each table marks such a row with :data:`MARK` and says how many
distinct sentences its runs wrote (``distinct_sentences`` of the runs' output diagnostics,
:mod:`crt_core.evaluation.diagnostics`) beside the constant sentence's scores.
"""
from __future__ import annotations

from typing import Any, Mapping

import pandas as pd

from crt_core.config import ABLATIONS, TARGETLESS_METHODS
from crt_core.config import sees_target as sees_target_streams

MARK = "‡"
BLIND_METHODS = TARGETLESS_METHODS      # no target stream at all
NAMES = {"sat": "SAT", "ort": "ORT", "crt": "CRT", "aben": "ABEN"}


def sees_target(method: str, condition: str) -> bool:
    """Does the model of ``method`` under ``condition`` receive the target? (:func:`crt_core.config.sees_target`
    with the condition's streams, the rule the training loop's stopping uses too.)"""
    return sees_target_streams(method, ABLATIONS[condition])


def blind_label(name: str, method: str, condition: str) -> str:
    """``name`` with :data:`MARK` appended when the row sees no target."""
    return name if sees_target(method, condition) else f"{name} {MARK}"


def blind_sides(df: pd.DataFrame) -> list[tuple[str, str]]:
    """The (method, condition) pairs of ``df``'s runs that see no target, in Table II then Table III order."""
    if df.empty:
        return []
    pairs = {(m, c) for m, c in zip(df["method"], df["condition"]) if not sees_target(m, c)}
    order = [*((m, "g") for m in BLIND_METHODS), *(("crt", c) for c in ABLATIONS)]
    return [p for p in order if p in pairs]


def side_name(method: str, condition: str) -> str:
    """"CRT (a)" for a CRT condition, the method's name otherwise."""
    return f"CRT ({condition})" if method == "crt" else NAMES.get(method, method)


def distinct_text(df: pd.DataFrame, method: str, condition: str, short: bool = False) -> str | None:
    """"1-2 distinct sentences for 481 test objects" (``short``: "1-2 of 481") over the side's runs, the least
    and the most of its seeds; None without the diagnostics."""
    if "distinct_sentences" not in df.columns:
        return None
    runs = df[(df["method"] == method) & (df["condition"] == condition)]
    counts = pd.to_numeric(runs["distinct_sentences"], errors="coerce").dropna().astype(int)
    if counts.empty:
        return None
    low, high = int(counts.min()), int(counts.max())
    span = f"{low}" if low == high else f"{low}-{high}"
    objects = pd.to_numeric(runs.get("test_objects", pd.Series(dtype=float)), errors="coerce").dropna()
    if short:
        return f"{span} of {int(objects.max())}" if len(objects) else span
    of = f" for {int(objects.max())} test objects" if len(objects) else ""
    return f"{span} distinct sentence{'s' if high != 1 else ''}{of}"


CONSTANT_WHAT = ("the constant sentence (the training sentence with the best CIDEr-D on the train split among "
                 "those tried, crt_core.experiments.calibration, said for every test object)")


def constant_text(calibration: Mapping[str, Mapping[str, Any]] | str | None,
                  metrics: tuple[str, ...] = ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D")) -> str:
    """The constant-sentence calibration row's scores in words, or why they are missing."""
    row = calibration.get("constant sentence") if isinstance(calibration, Mapping) else None
    if not row:
        return "the constant-sentence calibration row is missing (notebook 01 writes it)"
    values = ", ".join(f"{m} {float(row[m]):.1f}" for m in metrics if isinstance(row.get(m), (int, float)))
    return f"{CONSTANT_WHAT} scores {values}"


def above_constant_text(df: pd.DataFrame, sides: list[tuple[str, str]],
                        calibration: Mapping[str, Mapping[str, Any]] | str | None,
                        metrics: tuple[str, ...] = ("BLEU4", "CIDEr-D")) -> str | None:
    """Which blind sides score above the constant-sentence row (their mean over seeds, on ``metrics``), and so
    what that row is not: the best any constant sentence can score; None when none is above it."""
    row = calibration.get("constant sentence") if isinstance(calibration, Mapping) else None
    if not row:
        return None
    above = []
    for method, condition in sides:
        runs = df[(df["method"] == method) & (df["condition"] == condition)]
        means = {m: float(pd.to_numeric(runs[m], errors="coerce").mean()) for m in metrics
                 if m in runs.columns and isinstance(row.get(m), (int, float))}
        higher = [m for m, v in means.items() if v > float(row[m])]
        if higher:
            above.append(f"{side_name(method, condition)} " + ", ".join(
                f"{m} {means[m]:.1f} against {float(row[m]):.1f}" for m in higher))
    if not above:
        return None
    return (f"Their one or few sentences score above that row ({'; '.join(above)}): the row is not the best a "
            "constant sentence can score, only the best of the training sentences tried, by one metric on the "
            "train split, while a model that sees no target learns a wording of its own that fits many references at once.")


def _epoch_span(epochs: pd.Series) -> str:
    low, high = float(epochs.min()), float(epochs.max())
    return f"{low:.2f}" if f"{low:.2f}" == f"{high:.2f}" else f"{low:.2f}-{high:.2f}"


def early_checkpoint_text(df: pd.DataFrame, sides: list[tuple[str, str]]) -> str | None:
    """At which epochs the blind sides' checkpoints were selected (``best_epoch`` of the runs' training
    summaries, the least and the most over seeds) beside those of the runs in ``df`` that see the target, and,
    when every blind one comes before every seeing one, what that means for reading their collapse; None without
    the record."""
    if "best_epoch" not in df.columns:
        return None
    parts, blind_high = [], []
    for method, condition in sides:
        runs = df[(df["method"] == method) & (df["condition"] == condition)]
        epochs = pd.to_numeric(runs["best_epoch"], errors="coerce").dropna()
        if len(epochs):
            parts.append(f"{side_name(method, condition)} at epoch {_epoch_span(epochs)}")
            blind_high.append(float(epochs.max()))
    if not parts:
        return None
    seeing = pd.Series([sees_target(m, c) and not str(m).endswith("+scst")     # a fine-tuning counts its own epochs
                        for m, c in zip(df["method"], df["condition"])], index=df.index)
    others = pd.to_numeric(df.loc[seeing, "best_epoch"], errors="coerce").dropna()
    text = f"Their selected checkpoints: {'; '.join(parts)} (the least and the most over seeds"
    if others.empty:
        return text + ")."
    text += f"), those of the runs that see the target at epoch {_epoch_span(others)}"
    if max(blind_high) >= float(others.min()):
        return text + "."
    return (text + ": a collapsed row is also an early checkpoint, not input-blindness alone. For ORT an earlier "
            "measurement found its sentences as likely with another image's regions as with its own "
            "(docs/decisions.md, 'Runs that see no target'); SAT, which reads the whole image, was not measured so.")


def _rule_text(runs: pd.DataFrame) -> str | None:
    """"4 validations without a new best (at least 4 in all)" from the runs' recorded stopping rule, or None
    when a run does not record it (it predates the record) or the runs differ."""
    if runs.empty or not {"patience", "min_evals"} <= set(runs.columns):
        return None
    rules = {(p, m) for p, m in zip(runs["patience"], runs["min_evals"])}
    if len(rules) != 1 or any(pd.isna(v) for v in next(iter(rules))):
        return None
    patience, min_evals = (int(v) for v in next(iter(rules)))
    return f"{patience} validations without a new best (at least {min_evals} in all)"


def stopping_text(df: pd.DataFrame) -> str | None:
    """The sentence on the blind rows' own stopping rule (``train.blind_patience``, ``train.blind_min_evals``),
    read from the runs' metrics, when it differs from the other rows'; None otherwise."""
    if df.empty:
        return None
    blind = pd.Series([not sees_target(m, c) for m, c in zip(df["method"], df["condition"])], index=df.index)
    if not blind.any():
        return None
    theirs, others = _rule_text(df[blind]), _rule_text(df[~blind])
    if theirs is None or theirs == others:
        return None
    against = f", the other rows after {others}" if others else ""
    return (f"Their runs stop after {theirs}{against}: a model that cannot tell the objects apart is judged on "
            f"its first validations.")


def blind_note(df: pd.DataFrame, calibration: Mapping[str, Mapping[str, Any]] | str | None) -> str | None:
    """The note under a table with input-blind rows: which they are, their distinct-sentence counts per seed and
    the constant sentence's scores beside them; None when no row of ``df`` is blind."""
    sides = blind_sides(df)
    if not sides:
        return None
    parts = []
    for method, condition in sides:
        distinct = distinct_text(df, method, condition)
        parts.append(f"{side_name(method, condition)}: {distinct or 'distinct sentences not recorded'}")
    baselines = [NAMES[m] for m in BLIND_METHODS if any(s[0] == m for s in sides)]
    conditions = [f"({c})" for m, c in sides if m == "crt"]
    who = [f"{' and '.join(baselines)} {'has' if len(baselines) == 1 else 'have'} no target input"] if baselines else []
    if conditions:
        who.append(f"CRT {', '.join(conditions)} {'runs' if len(conditions) == 1 else 'run'} without the target "
                   f"stream x_targ")
    extra = [t for t in (above_constant_text(df, sides, calibration), stopping_text(df),
                         early_checkpoint_text(df, sides)) if t]
    return (f"{MARK} sees no target: {' and '.join(who)}. By design and faithfully to the paper such a model cannot "
            f"tell the objects of a scene apart, so on this corpus it collapses to a few sentences (the least and "
            f"the most over its seeds, from the runs' output diagnostics: {'; '.join(parts)}). Read these scores "
            f"beside the calibration: {constant_text(calibration)}." + "".join(f" {t}" for t in extra))
