"""The paper's claims, one row each, tested on our runs: does each ordering of Tables II and III hold here?

A claim compares side *a* with side *b* on one metric ("CRT above SAT on CIDEr-D"). Per row:

- **paper**: the paper's difference a − b (Tables II/III, MOS, error analysis; :mod:`.paper_numbers`). A row
  states the paper's direction: where the paper's numbers reverse the ordering a group claims (ABEN ahead of CRT
  on BLEU-4 in Table II), that metric's row swaps the sides ("ABEN above CRT", :func:`reversed_claim`) and says
  so, so a verdict always reads on the claim as named; a difference of 0.0 in the paper, e.g. (g) vs (f) on
  BLEU-4, keeps the claim's own direction "a above b" and is marked "tie in the paper";
- **ours**: a − b, each side the mean over its seeds of the corpus metric (test split, object unit);
- **95% CI**: a paired bootstrap over **test images** (:func:`.bootstrap.paired_seeds_bootstrap`): draw the
  test images with replacement, take every object of each drawn image for every run of both sides, recompute
  each run's corpus metric on the draw (BLEU-4 exactly from per-object n-gram statistics; ROUGE-L and CIDEr-D as
  the means of pycocoevalcap's per-object scores, which their corpus values are; METEOR as the mean of its
  per-sentence scores, an approximation of the jar's corpus score), average over seeds, take a − b;
- **verdict**: *holds* when the interval lies entirely on the paper's side of 0, *contradicted* when it lies
  entirely on the other side, *not shown* when it contains 0; "no data (reason)" or "n/a (reason)" otherwise;
- **paper's own evidence**: whether the paper's reported means ± std over its 5 runs separate the two sides at
  all: Welch's t on those numbers (:func:`crt_core.evaluation.welch.welch_t`, two-sided, level 0.05), e.g.
  (g) − (f) on CIDEr-D is +4.5 with stds 12.0 and 6.1, t = 0.75, p = 0.48: *not separated*, so a "not shown"
  here does not go against the paper's evidence. For the MOS the paper's own test (its p-value) is quoted.

Per-object scores come from each run's ``predictions.jsonl`` (:func:`.object_scores.run_object_scores`, cached
in ``RUN/object_scores.json``). SPICE claims are n/a while SPICE is (docs/design.md §2). MOS claims need
collected ratings; error-analysis claims need the annotation sheet's columns filled (per-sample shares ×100,
bootstrapped over the sheet's images).
"""
from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from crt_core.config import PROFILES, get_profile
from crt_core.evaluation.bootstrap import image_of, paired_image_bootstrap, paired_seeds_bootstrap
from crt_core.evaluation.identification import identification_hits
from crt_core.evaluation.metrics import Scorer
from crt_core.evaluation.object_scores import metric_statistic, object_vectors, run_object_scores
from crt_core.experiments.rerank_runs import pooled_identification_hits
from crt_core.report.human.error_analysis import read_predictions, read_sheet
from crt_core.report.human.mos import KEY_COLUMNS, parse_ratings, ratings_collected, read_csv_columns
from crt_core.evaluation.welch import welch_t
from crt_core.report.tables.paper_numbers import (PAPER_ERRORS, PAPER_MOS, PAPER_MOS_P, PAPER_RUNS, PAPER_TABLE_II,
                                                  PAPER_TABLE_III)
from crt_core.report.tables.provenance import spice_line
from crt_core.report.tables.table_format import Cell, Table
from crt_core.training.feeder import run_splits

CLAIM_METRICS = ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D")
VERDICTS = ("holds", "not shown", "contradicted")
N_BOOT = 2000
LEVEL = 0.95
PAPER_ALPHA = 0.05              # the level at which the paper's own numbers separate two sides (Welch's t)
SEPARATED, NOT_SEPARATED = "separated", "not separated"
NAMES = {"sat": "SAT", "aben": "ABEN", "ort": "ORT", "crt": "CRT"}
Side = tuple[str, str]          # (method, condition)


@dataclass
class ClaimRow:
    claim: str                  # "CRT above SAT"
    group: str                  # which statement of the paper it tests
    metric: str
    paper: float | None         # the paper's a − b
    ours: float | None = None   # our a − b (mean over seeds)
    low: float | None = None
    high: float | None = None
    verdict: str = "no data"
    detail: str = ""            # seeds / samples / images, or the reason for no data
    paper_evidence: str = "—"   # "separated (...)" / "not separated (...)": the paper's own numbers, see below

    def cells(self) -> list[Cell]:
        num = (lambda v: Cell(f"{v:+.1f}", value=v) if v is not None else Cell("—"))
        ci = Cell(f"[{self.low:+.1f}, {self.high:+.1f}]") if self.low is not None else Cell("—")
        return [Cell(self.claim), Cell(self.group), Cell(self.metric), num(self.paper), Cell(self.paper_evidence),
                num(self.ours), ci, Cell(self.verdict, bold=self.verdict in VERDICTS), Cell(self.detail)]


def verdict_phrase(row: ClaimRow) -> str:
    """The one form in which a generated sentence states a claims row's verdict, its words from
    :data:`VERDICTS`: "CRT (g) above (f) on CIDEr-D: not shown (ours -1.2, 95% CI [-4.4, +2.4])".
    :func:`crt_core.report.prose.sentence_check.wrong_verdicts` reads it back against the claims table."""
    if row.ours is None or row.low is None or row.high is None:
        return f"{row.claim} on {row.metric}: {row.verdict} ({row.detail or 'no interval'})"
    return (f"{row.claim} on {row.metric}: {row.verdict} (ours {row.ours:+.1f}, 95% CI "
            f"[{row.low:+.1f}, {row.high:+.1f}])")


def paper_evidence(a: tuple[float, float], b: tuple[float, float], n: int = PAPER_RUNS,
                   alpha: float = PAPER_ALPHA) -> str:
    """Do the paper's own mean ± std (over ``n`` runs each) of sides ``a`` and ``b`` separate them? Welch's t
    (:func:`crt_core.evaluation.welch.welch_t`) → "separated (t = …, df …, p = …)" when p < ``alpha``, else
    "not separated (…)"."""
    res = welch_t(a[0], a[1], n, b[0], b[1], n)
    word = SEPARATED if res.p < alpha else NOT_SEPARATED
    return f"{word} (t = {res.t:+.2f}, df {res.df:.1f}, p = {res.p:.2g})"


def verdict(paper: float | None, low: float, high: float) -> str:
    """holds / not shown / contradicted: the interval against 0 in the paper's direction (a tie: a above b)."""
    sign = -1.0 if paper is not None and paper < 0 else 1.0
    lo, hi = sorted((sign * low, sign * high))
    return "holds" if lo > 0 else "contradicted" if hi < 0 else "not shown"


def _paper_cell(side: Side, metric: str) -> tuple[float, float]:
    """The paper's (mean, std) of one side on one metric (Table II for the baselines, Table III for CRT)."""
    method, cond = side
    return (PAPER_TABLE_II[method] if cond == "g" and method != "crt" else PAPER_TABLE_III[cond])[metric]


def _paper(side: Side, metric: str) -> float:
    return _paper_cell(side, metric)[0]


def metric_claims() -> list[tuple[Side, Side, str, str]]:
    """(a, b, claim text, group) of every ordering the paper's Tables II and III state, each pair once."""
    out: dict[tuple[Side, Side], list[str]] = {}
    for base in ("sat", "aben", "ort"):
        out.setdefault((("crt", "g"), (base, "g")), []).append("CRT above the baselines (Table II)")
    for cond in "abcdef":
        out.setdefault((("crt", "g"), ("crt", cond)), []).append("all streams best (Table III)")
    for cond in "ce":
        out.setdefault((("crt", "f"), ("crt", cond)), []).append("destination helps")
    for a, b in (("e", "c"), ("g", "f")):
        out.setdefault((("crt", a), ("crt", b)), []).append("context helps")
    rows = []
    for (a, b), groups in out.items():
        la = "CRT (g)" if a == ("crt", "g") and b[0] == "crt" else ("CRT" if a == ("crt", "g") else f"({a[1]})")
        lb = NAMES[b[0]] if b[0] != "crt" else f"({b[1]})"
        rows.append((a, b, f"{la} above {lb}", "; ".join(groups)))
    return rows


# ------------------------------------------------------------------------------------------------ the rows
class _LazyScorer:
    """One :class:`~.metrics.Scorer` (one METEOR start), made only when a run has no cached object scores."""

    def __init__(self) -> None:
        self._scorer = None

    def score(self, *args: Any, **kwargs: Any) -> Any:
        if self._scorer is None:
            self._scorer = Scorer(spice="off")
        return self._scorer.score(*args, **kwargs)

    def close(self) -> None:
        if self._scorer is not None:
            self._scorer.close()


def _runs_of(df: pd.DataFrame, side: Side) -> list[str]:
    if df.empty:
        return []
    hit = df[(df["method"] == side[0]) & (df["condition"] == side[1])]
    return sorted(hit["run_id"])


def metric_claim_rows(results_dir: Path, df: pd.DataFrame, n_boot: int = N_BOOT, seed: int = 0,
                      scorer: Any = None) -> list[ClaimRow]:
    """Every :func:`metric_claims` pair on every metric of :data:`CLAIM_METRICS`, from the runs in ``df``."""
    own = scorer is None
    scorer = _LazyScorer() if own else scorer
    cache: dict[str, dict[str, Any] | str] = {}

    def scores(run_id: str) -> dict[str, Any] | str:
        if run_id not in cache:
            run_dir = results_dir / run_id
            if not (run_dir / "predictions.jsonl").is_file():
                cache[run_id] = f"{run_id} has no predictions.jsonl"
            else:
                cache[run_id] = run_object_scores(run_dir, scorer=scorer)
        return cache[run_id]

    rows = []
    try:
        for claim_a, claim_b, claim_text, group in metric_claims():
            for metric in CLAIM_METRICS:
                a, b, claim = claim_a, claim_b, claim_text
                reversed_in_paper = _paper(a, metric) - _paper(b, metric) < 0
                if reversed_in_paper:           # the row states the paper's own direction on this metric
                    a, b, claim = b, a, reversed_claim(claim)
                ra, rb = _runs_of(df, a), _runs_of(df, b)
                row = ClaimRow(claim, group, metric, round(_paper(a, metric) - _paper(b, metric), 1),
                               paper_evidence=paper_evidence(_paper_cell(a, metric), _paper_cell(b, metric)))
                if not ra or not rb:
                    row.detail = "no data: no finished run of " + " or ".join(
                        _side_text(s) for s, r in ((a, ra), (b, rb)) if not r)
                    rows.append(row)
                    continue
                got = [scores(r) for r in ra + rb]
                problems = [g for g in got if isinstance(g, str)]
                if problems:
                    row.detail = f"no data: {problems[0]}"
                    rows.append(row)
                    continue
                res = paired_seeds_bootstrap([object_vectors(g, metric) for g in got[:len(ra)]],
                                             [object_vectors(g, metric) for g in got[len(ra):]],
                                             metric_statistic(metric), n_boot=n_boot, level=LEVEL, seed=seed)
                row.ours, row.low, row.high = res["diff"], res["low"], res["high"]
                row.verdict = verdict(row.paper, res["low"], res["high"])
                row.detail = (f"seeds {len(ra)}/{len(rb)}, {res['n_samples']} objects, {res['n_images']} images"
                              + ("; tie in the paper" if row.paper == 0 else "")
                              + (f"; on {metric} the paper has {_side_text(a)} ahead of {_side_text(b)}, "
                                 f"against its group's claim, so this row states the paper's direction"
                                 if reversed_in_paper else ""))
                rows.append(row)
    finally:
        if own:
            scorer.close()
    return rows


def reversed_claim(claim: str) -> str:
    """"CRT above ABEN" → "ABEN above CRT": the claim as the paper's numbers state it where they reverse the
    ordering its group claims (on BLEU-4 Table II has ABEN ahead of CRT)."""
    a, sep, b = claim.partition(" above ")
    if not sep or not a or not b:
        raise ValueError(f"a claim reads 'A above B', got {claim!r}")
    return f"{b} above {a}"


def _side_text(side: Side) -> str:
    return f"{NAMES[side[0]]} ({side[1]})"


def spice_row(spice_reason: str) -> ClaimRow:
    return ClaimRow("every claim above", "Tables II and III", "SPICE", None, verdict="n/a",
                    detail=f"n/a: SPICE is not computed here ({spice_reason[:90]})")


def mos_rows(ratings_csv: Path | None, key_csv: Path | None, n_boot: int = N_BOOT, seed: int = 0
             ) -> list[ClaimRow]:
    """CRT above ABEN and the references above CRT on the MOS, paired by test object, bootstrapped over images."""
    specs = [("CRT above ABEN", "crt", "aben"), ("references above CRT", "reference", "crt")]
    evidence = {"aben": f"{SEPARATED} (the paper's test, p = {PAPER_MOS_P:.2g})",
                "crt": "— (the paper reports no test of this pair)"}
    rows = [ClaimRow(c, "MOS (intelligibility, 1-5)", "MOS", round(PAPER_MOS[a][0] - PAPER_MOS[b][0], 1),
                     paper_evidence=evidence[b]) for c, a, b in specs]
    if ratings_csv is None or key_csv is None or not ratings_csv.is_file() or not key_csv.is_file() \
            or not ratings_collected(ratings_csv):
        for r in rows:
            r.detail = "no data: no human ratings collected (crt human mos, notebook 06)"
        return rows
    ratings = parse_ratings(ratings_csv)
    key = read_csv_columns(key_csv, KEY_COLUMNS)
    joined = ratings[["row_id", "rating"]].merge(key[list(KEY_COLUMNS)], on="row_id", how="left")
    joined = joined[joined["rating"].notna()]
    per = joined.groupby(["system", "key"])["rating"].mean()
    for row, (_, a, b) in zip(rows, specs):
        sa = {k: float(v) for k, v in per.get(a, pd.Series(dtype=float)).items()}
        sb = {k: float(v) for k, v in per.get(b, pd.Series(dtype=float)).items()}
        if not set(sa) & set(sb):
            row.detail = f"no data: no test object rated for both {a} and {b}"
            continue
        res = paired_image_bootstrap(sa, sb, n_boot=n_boot, level=LEVEL, seed=seed)
        row.ours, row.low, row.high = res["diff"], res["low"], res["high"]
        row.verdict = verdict(row.paper, res["low"], res["high"])
        row.detail = f"{res['n_samples']} rated objects, {res['n_images']} images"
    return rows


ERROR_CLAIMS = (("serious target errors outnumber minor ones", ("STE",), ("MTE",)),
                ("target errors outnumber destination errors", ("STE", "MTE"), ("DE",)),
                ("serious target errors outnumber spatial-expression errors", ("STE",), ("SE",)))


def error_rows(sheet_csv: Path | None, n_boot: int = N_BOOT, seed: int = 0) -> list[ClaimRow]:
    """The error analysis's orderings as per-sample shares (×100) of the annotation sheet, bootstrapped over its
    images; a category nobody labelled gives "no data"."""
    rows = []
    sheet = read_sheet(sheet_csv) if sheet_csv is not None and sheet_csv.is_file() else None
    for claim, a, b in ERROR_CLAIMS:
        paper = float(sum(PAPER_ERRORS[c] for c in a) - sum(PAPER_ERRORS[c] for c in b))
        row = ClaimRow(claim, "error analysis (per 100 samples)", f"{'+'.join(a)} − {'+'.join(b)}", paper)
        rows.append(row)
        if sheet is None:
            row.detail = "no data: no annotation sheet (error_analysis.make_error_sheet, notebook 06)"
            continue
        blank = [c for c in (*a, *b) if pd.to_numeric(sheet[c], errors="coerce").isna().any()]
        if blank:
            row.detail = f"no data: column(s) {', '.join(blank)} not (fully) labelled in {sheet_csv.name}"
            continue
        keys = list(sheet["key"])
        share = {c: dict(zip(keys, 100.0 * pd.to_numeric(sheet[c]).to_numpy(dtype=float))) for c in (*a, *b)}
        sa = {k: sum(share[c][k] for c in a) for k in keys}
        sb = {k: sum(share[c][k] for c in b) for k in keys}
        res = paired_image_bootstrap(sa, sb, n_boot=n_boot, level=LEVEL, seed=seed)
        row.ours, row.low, row.high = res["diff"], res["low"], res["high"]
        row.verdict = verdict(row.paper, res["low"], res["high"])
        row.detail = f"{res['n_samples']} sampled outputs, {len({image_of(k) for k in keys})} images"
    return rows


# ------------------------------------------------------------------------------------------------ the table
CLAIMS_HEADER = ["claim", "paper's statement", "metric", "paper a − b", "paper's own evidence (Welch)", "ours a − b",
                 "95% CI (images)", "verdict", "data"]


def rerank_rows(results_dir: Path, profile: str | None, n_boot: int = N_BOOT, seed: int = 0) -> list[ClaimRow]:
    """Beyond the paper's tables, its stated goal ("an unambiguous instruction sentence that can accurately
    identify the target object"): listener reranking raises CRT's unique-identification share of look-alike
    targets. Per test key the hit (0/100) is averaged over the reranked seeds, for both decodings; the paired
    image bootstrap then tests reranked − plain (:mod:`crt_core.experiments.rerank_runs`)."""
    row = ClaimRow("CRT + listener reranking above CRT", "goal: an unambiguous instruction (section I; beyond "
                   "the tables)", "unique id. (look-alikes)", None)
    if profile is None:
        return []
    reranked, plain, seeds = pooled_identification_hits(results_dir, profile, "crt")
    if not seeds or not set(reranked) & set(plain):
        row.detail = "no data: no reranked CRT run (crt_core.experiments.rerank_runs, notebook 07)"
        return [row]
    res = paired_image_bootstrap(reranked, plain, n_boot=n_boot, level=LEVEL, seed=seed)
    row.ours, row.low, row.high = res["diff"], res["low"], res["high"]
    row.verdict = verdict(None, res["low"], res["high"])
    row.detail = f"{seeds} seed(s), {res['n_samples']} look-alike targets, {res['n_images']} images"
    return [row]


IDENTIFICATION_CLAIMS = (
    (("crt", "g"), ("crt", "f"), "CRT (g) above (f)",
     "the paper's thesis: context lets CRT single out the target (section I), measured where it must show"),
    (("crt-best", "g"), ("crt", "g"), "[ours] CRT + all the variants above CRT (g)",
     "ours: the named variant 'best' (crt_core.experiments.variants) against the faithful CRT"),
    (("crt-best", "g"), ("crt-best", "f"), "[ours] CRT + all the variants (g) above (f)",
     "ours: the paper's thesis (section I) tested on the named variant 'best'; (f) is the variant without the "
     "context stream X_cont (the paper's ablation (f))"),
)


def _seed_mean_hits(results_dir: Path, run_ids: Sequence[str], scenes: Sequence[Any]) -> dict[str, float]:
    """Per look-alike test key, the mean over the runs of its identification hit (0/100)."""
    pooled: dict[str, list[float]] = {}
    for run_id in run_ids:
        for k, v in identification_hits(read_predictions(results_dir / run_id), scenes).items():
            pooled.setdefault(k, []).append(v)
    return {k: sum(v) / len(v) for k, v in pooled.items() if len(v) == len(run_ids)}


def identification_claim_rows(results_dir: Path, df: pd.DataFrame, profile: str | None, n_boot: int = N_BOOT,
                              seed: int = 0, scenes: Sequence[Any] | None = None) -> list[ClaimRow]:
    """Unique identification of look-alike targets (:func:`crt_core.evaluation.identification.identification_hits`,
    ×100), side a − side b, each side's hits averaged over its seeds per target, paired bootstrap over images.
    ``scenes``: the test scenes (default: the profile's)."""
    rows = [ClaimRow(claim, group, "unique id. (look-alikes)", None) for _, _, claim, group in IDENTIFICATION_CLAIMS]
    scenes = _test_scenes(profile) if scenes is None else scenes
    for row, (a, b, _, _) in zip(rows, IDENTIFICATION_CLAIMS):
        ra, rb = _runs_of(df, a), _runs_of(df, b)
        if isinstance(scenes, str) or not ra or not rb:
            row.detail = scenes if isinstance(scenes, str) else "no data: no finished run of " + " or ".join(
                f"{s[0]} ({s[1]})" for s, r in ((a, ra), (b, rb)) if not r)
            continue
        missing = [r for r in ra + rb if not (results_dir / r / "predictions.jsonl").is_file()]
        if missing:
            row.detail = f"no data: {missing[0]} has no predictions.jsonl"
            continue
        ha, hb = _seed_mean_hits(results_dir, ra, scenes), _seed_mean_hits(results_dir, rb, scenes)
        if not set(ha) & set(hb):
            row.detail = "no data: no look-alike test target with synthetic metadata in both sides' predictions"
            continue
        res = paired_image_bootstrap(ha, hb, n_boot=n_boot, level=LEVEL, seed=seed)
        row.ours, row.low, row.high = res["diff"], res["low"], res["high"]
        row.verdict = verdict(None, res["low"], res["high"])
        row.detail = f"seeds {len(ra)}/{len(rb)}, {res['n_samples']} look-alike targets, {res['n_images']} images"
    return rows


def _test_scenes(profile: str | None) -> list[Any] | str:
    """The profile's test scenes (with their synthetic metadata), or the reason there are none."""
    if profile is None or profile not in PROFILES:
        return f"no data: profile {profile!r} has no test scenes to check against"
    try:
        return run_splits(get_profile(profile))[1].test
    except (OSError, ValueError) as err:
        return f"no data: the test scenes of profile {profile!r} cannot be read ({err})"


def claim_rows(results_dir: Path, df: pd.DataFrame, prov: dict[str, Any], sheet_csv: Path | None,
               ratings_csv: Path | None, key_csv: Path | None, n_boot: int = N_BOOT,
               profile: str | None = None) -> list[ClaimRow]:
    return [*metric_claim_rows(results_dir, df, n_boot=n_boot), spice_row(spice_line(prov)),
            *mos_rows(ratings_csv, key_csv, n_boot=n_boot), *error_rows(sheet_csv, n_boot=n_boot),
            *rerank_rows(results_dir, profile, n_boot=n_boot),
            *identification_claim_rows(results_dir, df, profile, n_boot=n_boot)]


def not_separated_in_paper(table: Table) -> set[str]:
    """The "claim on metric" names (as :func:`verdict_counts` gives them) whose paper's own evidence column says
    the paper's numbers do not separate the two sides."""
    col = {h: i for i, h in enumerate(table.header)}
    evidence = col.get(CLAIMS_HEADER[4])
    if evidence is None:
        return set()
    return {f"{row[col['claim']].text} on {row[col['metric']].text}" for row in table.rows
            if row[evidence].text.startswith(NOT_SEPARATED)}


def verdict_counts(table: Table) -> dict[str, list[str]]:
    """{verdict: ["claim on metric", ...]} read back from a claims :class:`Table`'s cells."""
    col = {h: i for i, h in enumerate(table.header)}
    out: dict[str, list[str]] = {v: [] for v in (*VERDICTS, "no data", "n/a")}
    for row in table.rows:
        v = row[col["verdict"]].text
        out.setdefault(v, []).append(f"{row[col['claim']].text} on {row[col['metric']].text}")
    return out


def table_claims(rows: Sequence[ClaimRow], prov: dict[str, Any], n_boot: int = N_BOOT) -> Table:
    counts = {v: sum(r.verdict == v for r in rows) for v in VERDICTS}
    notes = [
        f"Verdicts: {counts['holds']} hold, {counts['not shown']} not shown, {counts['contradicted']} contradicted "
        f"of {sum(counts.values())} tested claims.",
        "Scoring unit: object (one generated sentence per test (image, object), scored against all its "
        "instructions). Ours: a − b, each side the mean over its seeds of the corpus metric on the test split (×100).",
        f"95% CI: paired percentile bootstrap over test images ({n_boot} resamples, seed 0): the same drawn images "
        "for every run of both sides, each run's metric recomputed on the draw, then averaged over seeds.",
        "BLEU-4 is recomputed exactly per resample from per-object n-gram statistics (pycocoevalcap's corpus "
        "formula); corpus CIDEr-D and ROUGE-L are the means of per-object scores; METEOR's corpus score is "
        "approximated by the mean of its per-sentence scores.",
        "Verdict: holds = the interval lies entirely on the paper's side of 0; contradicted = entirely on the other "
        "side; not shown = it contains 0. A paper difference of +0.0 (a tie) is tested as 'a above b'.",
        "MOS and error claims are per test object / sampled output (×100 shares for errors), bootstrapped over images.",
        f"Paper's own evidence: Welch's t of the paper's a − b from its reported means ± std over its {PAPER_RUNS} "
        f"runs per side (crt_core.evaluation.welch; Welch–Satterthwaite degrees of freedom, two-sided): "
        f"'{SEPARATED}' when p < {PAPER_ALPHA:g}, else '{NOT_SEPARATED}'. Where the paper's own numbers do not "
        "separate the two sides, 'not shown' here agrees with the paper's evidence rather than going against it.",
    ]
    return Table("claims", "The paper's claims, tested on our runs (paired image bootstrap)", CLAIMS_HEADER,
                 [r.cells() for r in rows], notes, prov)
