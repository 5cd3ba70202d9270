"""Caption metrics on the paper's ×100 scale: BLEU4, ROUGE-L, METEOR, CIDEr-D and SPICE.

One call scores one generated sentence per sample id against all that id's references (docs/design.md §1: an id
is one (image, object), its references are all the object's instructions)::

    result = score({"1.png#0": "move the red can to the top left box"},
                   {"1.png#0": ["put the red can in the upper left bin", "move the red can to the top left box"]})
    result["CIDEr-D"], result["SPICE"], result.spice_status

The pipeline is coco-caption's (``pycocoevalcap``), so the numbers are comparable with the paper's:

1. PTBTokenizer: the Stanford CoreNLP 3.4.1 jar shipped with pycocoevalcap, run as ``-preserveLines -lowerCase``,
   then pycocoevalcap's punctuation list is dropped. Candidates and references are tokenised in one Java start.
2. BLEU4: pycocoevalcap ``Bleu(4)``, corpus-level with the "closest" reference length; the 4-gram value is kept.
3. ROUGE-L: pycocoevalcap ``Rouge`` (LCS F-measure, β = 1.2), mean over samples.
4. METEOR: the ``meteor-1.5.jar`` of pycocoevalcap with its command (``-stdio -l en -norm``) and protocol, started
   once per :class:`Scorer` (about 7-10 s) and closed cleanly.
5. CIDEr-D: pycocoevalcap ``Cider``. Its source (``pycocoevalcap/cider/cider_scorer.py``, checked for version 1.2)
   *is CIDEr-D* in the coco-caption sense, although the class is called ``Cider``: term frequencies are clipped
   (``min(g_hyp, g_ref) · g_ref`` in the dot product), a Gaussian length penalty ``exp(-δ²/(2σ²))`` with σ = 6 is
   applied, the n = 1..4 cosines are averaged, divided by the number of references and multiplied by 10
   (Vedantam et al. 2015, section 4.4). Document frequencies come from the scored split's own references (the
   "corpus" df mode), ``idf = log(#samples) - log(max(1, df))``. As in that code, the length δ is counted in
   bigrams (words - 1), which equals the word-count difference for non-empty sentences. With a single sample
   every idf is 0, so CIDEr-D is 0 by construction. :func:`cider_d` is the direct entry point; the tests check
   it against hand-computed values, clipping and penalty included.
6. SPICE: real or absent. pycocoevalcap's ``spice-1.0.jar`` runs only when the two Stanford CoreNLP 3.6.0 jars
   are present (see :func:`spice_status`); on Java ≥ 9 it is started with ``--add-opens`` flags and without
   ``-cache`` (docs/design.md §2). Otherwise SPICE is NaN and ``result.spice_status`` says why. It is never 0 and
   never replaced by another metric; :func:`selection_metric` falls back to CIDEr-D explicitly.

The Java drivers for PTBTokenizer and METEOR are in :mod:`.java`, SPICE's in :mod:`.spice`; their names are
re-exported here, so ``metrics.spice_status()`` and ``metrics.Meteor`` are the entry points.
"""
from __future__ import annotations

import contextlib
import io
import math
from collections.abc import Mapping, Sequence
from typing import Any

from pycocoevalcap.bleu.bleu import Bleu
from pycocoevalcap.cider.cider import Cider
from pycocoevalcap.rouge.rouge import Rouge

from crt_core.data.vocab import tokenize
from crt_core.errors import UserError
from crt_core.evaluation.java import (Meteor, java_major_version, parse_java_version, ptb_tokenize,  # noqa: F401
                                      require_java)
from crt_core.evaluation.meteor_server import SharedMeteor, shared_meteor_wanted
from crt_core.evaluation.spice import (CORENLP_JARS, FETCH_HINT, SPICE_ADD_OPENS, SPICE_JAR,  # noqa: F401
                                       SPICE_LIB_ENV, SPICE_MAIN_CLASS, run_spice, spice_command, spice_lib_dir,
                                       spice_status)
from crt_core.stage_timing import SCORING, stage

METRIC_KEYS: tuple[str, ...] = ("BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "SPICE")
SCALE = 100.0   # the paper reports every metric ×100

class MetricsInputError(UserError):
    """Candidates or references are malformed; the message names the offending sample id and field."""


# ----------------------------------------------------------------------------------------------------------------
# the result


class ScoreResult(dict):
    """``{"BLEU4", "ROUGE-L", "METEOR", "CIDEr-D", "SPICE"} → float`` on the ×100 scale, plus provenance.

    Attributes:
        spice_available: whether SPICE was really computed.
        spice_status: ``"ok: ..."`` when computed, else the reason it is NaN.
        per_sample: metric → {sample id → score ×100}. BLEU4 here is the sentence-level BLEU of the same scorer
            (the corpus value is not their mean); SPICE is absent when unavailable.
        n_samples: number of scored ids.
        tokens: ``(candidates, references)`` after the PTB tokenizer ({id: text}, {id: [text, ...]}), the text
            every metric saw (:mod:`.object_scores` keeps BLEU's n-gram statistics from it); None if not scored.

    A subset asked for with ``score(..., metrics=...)`` holds only those keys.
    """

    def __init__(self, scores: Mapping[str, float], spice_available: bool, spice_status: str,
                 per_sample: dict[str, dict[str, float]], n_samples: int) -> None:
        super().__init__((k, float(scores[k])) for k in METRIC_KEYS if k in scores)
        self.spice_available = spice_available
        self.spice_status = spice_status
        self.per_sample = per_sample
        self.n_samples = n_samples
        self.tokens: tuple[dict[str, str], dict[str, list[str]]] | None = None

    def to_json(self) -> dict[str, Any]:
        """JSON-safe summary: NaN becomes ``None`` (JSON has no NaN), the SPICE status is kept beside it."""
        return {"scores": {k: (None if math.isnan(v) else v) for k, v in self.items()},
                "spice_available": self.spice_available, "spice_status": self.spice_status,
                "selection_metric": selection_metric(self), "n_samples": self.n_samples}

    def __repr__(self) -> str:
        body = ", ".join(f"{k}={v:.2f}" for k, v in self.items())
        return f"ScoreResult({body}; SPICE: {self.spice_status})"


def selection_metric(result: Mapping[str, float]) -> str:
    """The metric checkpoints are selected on: "SPICE" (the paper's choice) when it was computed, else "CIDEr-D"."""
    available = getattr(result, "spice_available", None)
    spice = result.get("SPICE", float("nan"))
    if available is False or spice is None or (isinstance(spice, float) and math.isnan(spice)):
        return "CIDEr-D"
    return "SPICE"


# ----------------------------------------------------------------------------------------------------------------
# input checks


def validate_inputs(candidates: Any, references: Any) -> None:
    """Raise :class:`MetricsInputError` naming the sample id and field unless the inputs are scoreable.

    Rules: both are mappings with the same, non-empty set of string ids; a candidate is a string (empty is
    allowed and scores 0); references are a non-empty list of non-blank strings.
    """
    if not isinstance(candidates, Mapping):
        raise MetricsInputError(f"candidates: expected a dict id -> sentence, got {type(candidates).__name__}")
    if not isinstance(references, Mapping):
        raise MetricsInputError(f"references: expected a dict id -> list of sentences, "
                                f"got {type(references).__name__}")
    if not candidates:
        raise MetricsInputError("candidates: no samples to score")
    for name, mapping in (("candidates", candidates), ("references", references)):
        for key in mapping:
            if not isinstance(key, str):
                raise MetricsInputError(f"{name}: id {key!r} is {type(key).__name__}, expected str")
    missing = [k for k in candidates if k not in references]
    extra = [k for k in references if k not in candidates]
    if missing or extra:
        parts = []
        if missing:
            parts.append(f"{len(missing)} candidate id(s) without references, e.g. {missing[:3]}")
        if extra:
            parts.append(f"{len(extra)} reference id(s) without a candidate, e.g. {extra[:3]}")
        raise MetricsInputError("candidates and references have different ids: " + "; ".join(parts))
    for key, cand in candidates.items():
        if not isinstance(cand, str):
            raise MetricsInputError(f"candidates[{key!r}]: expected one string, got {type(cand).__name__}")
    for key, refs in references.items():
        if isinstance(refs, str) or not isinstance(refs, Sequence):
            raise MetricsInputError(f"references[{key!r}]: expected a list of strings, got {type(refs).__name__}")
        if len(refs) == 0:
            raise MetricsInputError(f"references[{key!r}]: empty list; every id needs at least one reference")
        for i, ref in enumerate(refs):
            if not isinstance(ref, str):
                raise MetricsInputError(f"references[{key!r}][{i}]: expected a string, got {type(ref).__name__}")
            if not ref.strip():
                raise MetricsInputError(f"references[{key!r}][{i}]: blank reference sentence")


# ----------------------------------------------------------------------------------------------------------------
# the pure-Python metrics (pycocoevalcap), on tokenised text, raw 0..1 (CIDEr-D 0..10) scale


def bleu4(candidates: Mapping[str, str], references: Mapping[str, list[str]]) -> tuple[float, list[float]]:
    """Corpus BLEU-4 ("closest" reference length) and the per-sample sentence BLEU-4, from pycocoevalcap."""
    gts = {k: list(references[k]) for k in candidates}
    res = {k: [candidates[k]] for k in candidates}
    with contextlib.redirect_stdout(io.StringIO()):
        corpus, per = Bleu(4).compute_score(gts, res, verbose=0)
    return float(corpus[3]), [float(x) for x in per[3]]


def rouge_l(candidates: Mapping[str, str], references: Mapping[str, list[str]]) -> tuple[float, list[float]]:
    """Mean ROUGE-L (LCS F-measure, β = 1.2) and per-sample values, from pycocoevalcap."""
    gts = {k: list(references[k]) for k in candidates}
    res = {k: [candidates[k]] for k in candidates}
    mean, per = Rouge().compute_score(gts, res)
    return float(mean), [float(x) for x in per]


def cider_d(candidates: Mapping[str, str], references: Mapping[str, list[str]],
            sigma: float = 6.0) -> tuple[float, list[float]]:
    """CIDEr-D (Vedantam et al. 2015; coco-caption's code) and per-sample values, raw scale (×10 built in).

    pycocoevalcap's ``Cider`` computes CIDEr-D: clipped n-gram tf-idf cosine for n = 1..4, Gaussian length
    penalty with ``sigma``, mean over n, divided by the number of references, ×10. Document frequencies are
    taken from these references (the scored split), see the module docstring.
    """
    gts = {k: list(references[k]) for k in candidates}
    res = {k: [candidates[k]] for k in candidates}
    mean, per = Cider(sigma=sigma).compute_score(gts, res)
    return float(mean), [float(x) for x in per]


@stage(SCORING)
def fast_cider_d(candidates: Mapping[str, str], references: Mapping[str, list[str]]) -> dict[str, float]:
    """CIDEr-D ×100 without any Java start: tokens from :func:`crt_core.data.vocab.tokenize`, which follows the
    PTB tokenizer's conventions (lower case, clitics split, punctuation dropped). For periodic validation, where
    only the ranking of checkpoints matters; reported test scores always use :func:`score`."""
    validate_inputs(candidates, references)
    cand = {k: " ".join(tokenize(v)) for k, v in candidates.items()}
    refs = {k: [" ".join(tokenize(r)) for r in references[k]] for k in candidates}
    return {"CIDEr-D": SCALE * cider_d(cand, refs)[0]}


# ----------------------------------------------------------------------------------------------------------------
# the scorer


class Scorer:
    """Scores many splits with one METEOR start; ``close()`` it or use ``with Scorer() as s: s.score(...)``.

    ``spice``: ``"auto"`` computes SPICE when :func:`spice_status` says it can (a failed run gives NaN with the
    error as the reason), ``"required"`` raises instead of giving NaN, ``"off"`` never runs it.
    """

    def __init__(self, spice: str = "auto", java: str = "java", spice_timeout: float | None = None) -> None:
        if spice not in ("auto", "required", "off"):
            raise ValueError(f"spice must be 'auto', 'required' or 'off', got {spice!r}")
        self.spice = spice
        self.java = java
        self.spice_timeout = spice_timeout
        self._meteor: Meteor | SharedMeteor | None = None

    def _meteor_scorer(self) -> Meteor | SharedMeteor:
        """This scorer's METEOR: its own process, or the job's shared one with ``$CRT_METEOR_SERVER=1``
        (:mod:`crt_core.evaluation.meteor_server`; the same scores)."""
        if self._meteor is None:
            self._meteor = SharedMeteor(java=self.java) if shared_meteor_wanted() else Meteor(java=self.java)
        return self._meteor

    @stage(SCORING)
    def score(self, candidates: Mapping[str, str], references: Mapping[str, Sequence[str]],
              metrics: Sequence[str] = METRIC_KEYS) -> ScoreResult:
        """``metrics`` picks a subset (periodic validation scores only what it selects on); the result then
        holds only those keys. METEOR's Java process starts only when METEOR is asked for."""
        unknown = [m for m in metrics if m not in METRIC_KEYS]
        if unknown or not metrics:
            raise ValueError(f"metrics must be a non-empty subset of {METRIC_KEYS}, got {list(metrics)}")
        validate_inputs(candidates, references)
        ids = list(candidates)
        flat = [candidates[k] for k in ids] + [r for k in ids for r in references[k]]
        tokens = ptb_tokenize(flat, java=self.java)
        cand_tok = dict(zip(ids, tokens[: len(ids)]))
        ref_tok: dict[str, list[str]] = {}
        pos = len(ids)
        for k in ids:
            n = len(references[k])
            ref_tok[k] = tokens[pos: pos + n]
            pos += n

        raw: dict[str, float] = {}
        per: dict[str, dict[str, float]] = {}
        scorers = {
            "BLEU4": lambda: bleu4(cand_tok, ref_tok),
            "ROUGE-L": lambda: rouge_l(cand_tok, ref_tok),
            "METEOR": lambda: self._meteor_scorer().score([cand_tok[k] for k in ids], [ref_tok[k] for k in ids]),
            "CIDEr-D": lambda: cider_d(cand_tok, ref_tok),
        }
        for name, compute in scorers.items():
            if name not in metrics:
                continue
            raw[name], values = compute()
            per[name] = {k: SCALE * v for k, v in zip(ids, values)}
            if not all(math.isfinite(v) for v in [raw[name], *values]):
                raise RuntimeError(f"{name} is not finite ({raw[name]}); this is a bug, not a score")
        if "SPICE" not in metrics:
            result = ScoreResult({k: SCALE * v for k, v in raw.items()}, spice_available=False,
                                 spice_status="SPICE not requested", per_sample=per, n_samples=len(ids))
            result.tokens = (cand_tok, ref_tok)
            return result

        spice_ok, status = (False, "SPICE disabled by the caller (spice='off')") if self.spice == "off" \
            else spice_status(java=self.java)
        raw["SPICE"] = float("nan")
        if spice_ok:
            try:
                raw["SPICE"], spice_per, note = run_spice(cand_tok, ref_tok, java=self.java,
                                                          timeout=self.spice_timeout)
                per["SPICE"] = {k: SCALE * v for k, v in spice_per.items()}
                status += note
            except RuntimeError as err:
                if self.spice == "required":
                    raise
                spice_ok, status = False, f"SPICE failed: {err}"
        elif self.spice == "required":
            raise RuntimeError(status)
        scores = {k: SCALE * v for k, v in raw.items()}
        result = ScoreResult(scores, spice_available=spice_ok, spice_status=status, per_sample=per,
                             n_samples=len(ids))
        result.tokens = (cand_tok, ref_tok)
        return result

    def close(self) -> None:
        if self._meteor is not None:
            self._meteor.close()
            self._meteor = None

    def __enter__(self) -> "Scorer":
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()


def score(candidates: Mapping[str, str], references: Mapping[str, Sequence[str]],
          spice: str = "auto", metrics: Sequence[str] = METRIC_KEYS) -> ScoreResult:
    """Score one sentence per id against that id's references; see the module docstring. One Java start each.
    ``metrics`` picks a subset of ``METRIC_KEYS`` (the result then holds only those)."""
    with Scorer(spice=spice) as scorer:
        return scorer.score(candidates, references, metrics=metrics)
