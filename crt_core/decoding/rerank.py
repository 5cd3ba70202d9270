"""Listener-reranked decoding: among a speaker's candidate instructions, return the one a listener can act on.

Beam search returns the most probable, often shortest sentence ("move the green tube to the upper left box")
even when two green tubes lie side by side. Speaker-listener reranking (Andreas & Klein 2016, "Reasoning about
pragmatics with neural listeners and speakers"; Cohn-Gordon et al. 2018; the discriminability objective of
Luo et al. 2018) keeps the speaker but re-scores its candidates with a listener (:mod:`crt_core.models.listener`):

    score(y) = log p_speaker(y | x) / lp(|y|)  +  λ · log p_listener(target, destination | y, scene)
    (unnumbered, speaker-listener reranking; lp is beam search's GNMT length penalty, 1 at α = 0)

- **Candidates**: all K final beams of a beam search of size K (``beam_search(return_all=True)``; their speaker
  score is the beam's own) and/or nucleus samples (speaker score by teacher forcing, length-normalised the same
  way). Duplicates and unfinished sentences are not candidates (unless nothing else is left).
- **Listener term**: log softmax of the listener's target logits at the queried object plus that of its
  destination logits at the queried bin, over the whole scene (every annotated object, the four bins).
- **A spatial-plan model** (``model.plan``, the variants' "this sentence needs a spatial expression" decision,
  :mod:`crt_core.models.spatial_plan`): only the candidates whose own text label
  (:func:`crt_core.evaluation.identification.plan_label`, passed in by the callers) agrees with the model's
  plan for the query compete, as its beam output honours the plan
  (:func:`crt_core.decoding.plan.plan_consistent_beam_search`); a query none of whose candidates agrees keeps
  them all (:func:`restrict_to_plan`). Without this the listener, which
  reads canonical descriptions best, prefers the candidate that drops the planned spatial expression (measured:
  docs/decisions.md).
- With λ = 0 and beam candidates only, the choice is exactly beam search's output (tested).

It works for every method through :class:`~crt_core.models.base.CaptionModel` (CRT, ORT, SAT, ABEN).

**Two listeners.** The reranking listener is trained on the *train split only*, with a seed different from the
evaluation listener's (:func:`crt_core.experiments.listener_runs.load_or_train_listener`, seed 0 by default), so
that scoring reranked output with the evaluation listener is not self-confirming;
:func:`crt_core.training.listener.check_listeners_independent` enforces both and the
provenance of every result says which listener did what. λ and K are chosen on the *valid* split
(``crt_core.experiments.rerank_study.tune_rerank``).
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Any, Sequence

import torch
from torch import Tensor

from crt_core.config import MAX_LEN
from crt_core.data.vocab import BOS_ID, EOS_ID, PAD_ID, Vocabulary
from crt_core.decoding.plan import PlanLabel
from crt_core.decoding.search import beam_search, length_penalty_factor, sample_decode
from crt_core.features.listener_batch import ListenerExample, collate, listener_inputs
from crt_core.models.base import CaptionModel, FeatureBatch
from crt_core.stage_timing import LISTENER, SAMPLING, stage


@dataclass
class RerankConfig:
    """How candidates are made and scored; saved with every reranked output (``record``)."""

    rerank_lambda: float = 1.0         # λ: weight of log p_listener
    rerank_candidates: int = 5         # K: beam size; all K final beams are candidates (0: no beam candidates)
    rerank_samples: int = 0            # nucleus samples added to the candidates
    top_p: float = 0.9
    length_penalty: float = 0.0        # α of lp(len), as the beam uses it
    max_len: int = MAX_LEN
    seed: int = 0                      # sampling seed
    rerank_listener: str | None = None  # path of the reranking listener checkpoint

    def __post_init__(self) -> None:
        if self.rerank_candidates < 0 or self.rerank_samples < 0 or self.rerank_candidates + self.rerank_samples < 1:
            raise ValueError(f"rerank: need at least one candidate (rerank_candidates {self.rerank_candidates}, "
                             f"rerank_samples {self.rerank_samples})")
        if not self.rerank_lambda >= 0.0:
            raise ValueError(f"rerank: rerank_lambda must be >= 0, got {self.rerank_lambda}")
        if not 0.0 < self.top_p <= 1.0:
            raise ValueError(f"rerank: top_p must be in (0, 1], got {self.top_p}")

    def record(self) -> dict[str, Any]:
        return asdict(self)


@dataclass(frozen=True)
class Query:
    """What one decoded sentence must identify: object ``target`` of ``image_file`` and bin ``dest``."""

    image_file: str
    target: int
    dest: str


@dataclass
class Candidates:
    tokens: Tensor      # (B, C, T) long, the tokens after BOS
    speaker: Tensor     # (B, C) log p_speaker / lp(len); -inf where not a candidate
    source: list[str]   # C entries: "beam" | "sample"


# ----------------------------------------------------------------------------------------------- candidates

def _pad_to(t: Tensor, length: int) -> Tensor:
    return torch.nn.functional.pad(t, (0, length - t.shape[-1]), value=PAD_ID) if t.shape[-1] < length else t


@stage(SAMPLING)
def speaker_logprob(model: CaptionModel, batch: FeatureBatch, tokens: Tensor, length_penalty: float = 0.0) -> Tensor:
    """Teacher-forced log p_speaker of each candidate up to its EOS, / lp(len): tokens (B, C, T) → (B, C);
    -inf for a candidate without EOS (unfinished)."""
    b, c, t = tokens.shape
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():
            rows = batch.index_select(torch.arange(b, device=tokens.device).repeat_interleave(c))
            flat = tokens.reshape(b * c, t)
            seq = torch.cat([torch.full_like(flat[:, :1], BOS_ID), flat], dim=1)     # (B·C, 1 + T)
            logp = torch.log_softmax(model(rows, seq[:, :-1]).logits.float(), dim=-1)
            tok_lp = logp.gather(2, flat[..., None])[..., 0]                          # (B·C, T)
    finally:
        model.train(was_training)
    live = flat != PAD_ID
    total = (tok_lp * live).sum(dim=1)
    lengths = live.sum(dim=1)
    score = total / length_penalty_factor(lengths, length_penalty)
    return score.masked_fill(~(flat == EOS_ID).any(dim=1), float("-inf")).view(b, c)


def make_candidates(model: CaptionModel, batch: FeatureBatch, cfg: RerankConfig,
                    generator: torch.Generator | None = None) -> Candidates:
    """All K final beams (their beam scores) then ``rerank_samples`` nucleus samples (teacher-forced scores)."""
    parts, scores, source = [], [], []
    if cfg.rerank_candidates:
        toks, sc = beam_search(model, batch, beam_size=cfg.rerank_candidates, max_len=cfg.max_len,
                               length_penalty=cfg.length_penalty, return_scores=True, return_all=True)
        parts.append(toks)
        scores.append(sc.float())
        source += ["beam"] * cfg.rerank_candidates
    if cfg.rerank_samples:
        toks = sample_decode(model, batch, max_len=cfg.max_len, top_p=cfg.top_p, num=cfg.rerank_samples,
                             generator=generator)
        parts.append(toks)
        scores.append(speaker_logprob(model, batch, toks, cfg.length_penalty))
        source += ["sample"] * cfg.rerank_samples
    length = max(p.shape[-1] for p in parts)
    return Candidates(torch.cat([_pad_to(p, length) for p in parts], dim=1), torch.cat(scores, dim=1), source)


# ----------------------------------------------------------------------------------------------- listener term

@stage(LISTENER)
@torch.no_grad()
def listener_logprob(listener: Any, sentences: Sequence[Sequence[str]], queries: Sequence[Query], scenes: Any,
                     vocab: Vocabulary, batch_size: int = 256) -> tuple[Tensor, Tensor]:
    """log p_listener(target) + log p_listener(dest) of every candidate sentence → (B, C), and whether the
    listener's argmax picks both right (B, C) bool. ``scenes``: anything with ``images[image_file]`` holding
    ``object_feats, object_boxes, bin_feats, bin_boxes`` (a FeatureStore)."""
    c = len(sentences[0]) if sentences else 0
    if len(sentences) != len(queries) or any(len(r) != c for r in sentences):
        raise ValueError(f"listener_logprob: need {len(queries)} rows of equally many candidates")
    examples = [ListenerExample(q.image_file, q.target, q.dest, s) for q, row in zip(queries, sentences) for s in row]
    listener.eval()
    lp, ok = [], []
    for start in range(0, len(examples), batch_size):
        chunk = examples[start: start + batch_size]
        batch = collate(chunk, scenes, vocab)
        t_logits, d_logits = listener(*listener_inputs(batch))
        t_lp = torch.log_softmax(t_logits, dim=-1).gather(1, batch["target"][:, None])[:, 0]
        d_lp = torch.log_softmax(d_logits, dim=-1).gather(1, batch["dest"][:, None])[:, 0]
        lp.append(t_lp + d_lp)
        ok.append((t_logits.argmax(-1) == batch["target"]) & (d_logits.argmax(-1) == batch["dest"]))
    return torch.cat(lp).view(len(queries), c), torch.cat(ok).view(len(queries), c)


# ----------------------------------------------------------------------------------------------- selection

def valid_candidates(sentences: Sequence[Sequence[str]], speaker: Tensor) -> Tensor:
    """(B, C) bool: finite speaker score and not a repeat of an earlier candidate's text; when a row has none
    left, its best-scored candidate is kept so every query gets a sentence."""
    valid = torch.isfinite(speaker).clone()
    for i, row in enumerate(sentences):
        seen: set[str] = set()
        for j, s in enumerate(row):
            if s in seen:
                valid[i, j] = False
            elif valid[i, j]:
                seen.add(s)
        if not valid[i].any():
            valid[i, int(speaker[i].nan_to_num(neginf=-1e30).argmax())] = True
    return valid


@torch.no_grad()
def plan_agreement(model: CaptionModel, batch: FeatureBatch, sentences: Sequence[Sequence[str]],
                   plan_label: PlanLabel | None) -> Tensor | None:
    """(B, C) bool: whether each candidate's text label (``plan_label``, the callers pass
    :func:`crt_core.evaluation.identification.plan_label`, a layer above this one) equals the model's spatial plan
    for its query (``model.encode(batch)["plan"]``); None for a model without a plan (the paper's models), whose
    candidates all compete. A plan model without ``plan_label`` is a ValueError, never a silent plan-blind
    choice."""
    if model.plan is None:
        return None
    if plan_label is None:
        raise ValueError("reranking a spatial-plan model needs plan_label "
                         "(crt_core.evaluation.identification.plan_label) to keep the candidates its plan allows")
    plans = model.encode(batch)["plan"].tolist()                                     # (B,) 0/1
    if len(plans) != len(sentences):
        raise ValueError(f"plan_agreement: {len(plans)} plans for {len(sentences)} rows of candidates")
    return torch.tensor([[plan_label(s) == int(p) for s in row] for row, p in zip(sentences, plans)],
                        dtype=torch.bool).reshape(len(sentences), -1)


def restrict_to_plan(valid: Tensor, agree: Tensor | None) -> Tensor:
    """(B, C) bool: ``valid`` and ``agree`` in each row where some valid candidate agrees with the plan; a row
    where none does keeps ``valid`` (every query gets a sentence). ``agree`` None: ``valid`` unchanged."""
    if agree is None:
        return valid
    if agree.shape != valid.shape:
        raise ValueError(f"restrict_to_plan: agreement {tuple(agree.shape)} for candidates {tuple(valid.shape)}")
    both = valid & agree
    return torch.where(both.any(dim=1, keepdim=True), both, valid)


def rerank_select(speaker: Tensor, listener_lp: Tensor, valid: Tensor, lam: float, top_n: int = 1) -> Tensor:
    """Indices (B, top_n) of the best candidates by speaker + λ·listener among the valid ones, best first
    (-1 where a row has fewer valid candidates). λ = 0 ranks by the speaker score alone (ties: lower index)."""
    combined = speaker if lam == 0.0 else speaker + lam * listener_lp
    combined = combined.masked_fill(~valid, float("-inf"))
    order = combined.sort(dim=1, descending=True, stable=True).indices[:, :top_n]
    return order.masked_fill(~valid.gather(1, order), -1)


def rerank_decode(model: CaptionModel, batch: FeatureBatch, queries: Sequence[Query], scenes: Any, vocab: Vocabulary,
                  listener: Any, cfg: RerankConfig, generator: torch.Generator | None = None, top_n: int = 1,
                  keep_candidates: bool = False, plan_label: PlanLabel | None = None) -> list[dict[str, Any]]:
    """One entry per query: ``{"sentences": best top_n by the reranking score[, "candidates": [{"sentence",
    "source", "speaker", "listener", "combined", "chosen"}]]}``. ``plan_label``: needed for a spatial-plan
    model (:func:`plan_agreement`)."""
    if len(queries) != batch.batch_size:
        raise ValueError(f"rerank_decode: {len(queries)} queries for a batch of {batch.batch_size}")
    cand = make_candidates(model, batch, cfg, generator)
    sentences = [[vocab.decode(r) for r in rows] for rows in cand.tokens.cpu().tolist()]
    speaker = cand.speaker.cpu()
    lis, _ = listener_logprob(listener, sentences, queries, scenes, vocab)
    valid = restrict_to_plan(valid_candidates(sentences, speaker), plan_agreement(model, batch, sentences, plan_label))
    chosen = rerank_select(speaker, lis, valid, cfg.rerank_lambda, top_n)
    out = []
    for i, row in enumerate(sentences):
        picks = [j for j in chosen[i].tolist() if j >= 0]
        entry: dict[str, Any] = {"sentences": [row[j] for j in picks]}
        if keep_candidates:
            entry["candidates"] = [
                {"sentence": s, "source": cand.source[j], "speaker": round(float(speaker[i, j]), 4),
                 "listener": round(float(lis[i, j]), 4),
                 "combined": round(float(speaker[i, j] + cfg.rerank_lambda * lis[i, j]), 4),
                 "valid": bool(valid[i, j]), "chosen": j in picks} for j, s in enumerate(row)]
        out.append(entry)
    return out
