"""Greedy decoding, batched beam search with cached keys/values, and nucleus sampling, for any CaptionModel.

All three take a :class:`~crt_core.models.base.FeatureBatch` on the model's device and return token ids
``(B, T)`` (sampling: ``(B, num, T)``), long: the tokens after BOS, ending with EOS, PAD after it.
``max_len`` counts word tokens without EOS (as ``DataConfig.max_len`` does), so at most ``max_len + 1`` steps
run and T ≤ max_len + 1; a sentence that never emitted EOS within them simply has none. Decoding stops early
once every row has emitted EOS. The model is put in eval mode for the call and its mode restored after.

Beam search (``beam_search``) flattens samples × beams into B·k rows: the first step, where a sample's k beams
are still the same BOS prefix, runs once per sample and the cache is then widened to the k beams by the first
reorder (index (B·k,) into B rows); after it the encoder state is expanded once
(``model.expand_state``: by default ``repeat_interleave``; CRT shares the encoder keys among a sample's rows) and
the decoder cache follows the surviving beams every step (``model.reorder_cache``: by default ``index_select`` on
dim 0; CRT reorders its preallocated cache into a spare buffer, ``models.kv_cache``). A finished beam keeps its
slot and its score and emits PAD at zero cost; the search stops
when all beams of all samples have finished. Candidates are ranked by score / lp(len) with GNMT's length
penalty lp(len) = ((5 + len) / 6)^α (Wu et al. 2016), len = generated tokens including EOS; α = 0 (the
default) ranks by the summed log-probability. The best finished beam is returned; if no beam of a sample
finished by max_len, the best unfinished one is. ``use_cache=False`` recomputes the full prefix with
``decode_prefix`` every step on the plainly repeated state: the slow reference the cached path must match token
for token.

Attention capture convention: a model whose state was encoded with ``capture_attention=True`` puts the current
step's attention over its inputs (any shape (B, ...)) in ``cache["attention"]``; ``greedy_decode(...,
return_attention=True)`` stacks it into (B, T, ...), zeroed at PAD positions. For CRT/ORT it is the
cross-attention over regions, (B, T, L, H, R).
"""
from __future__ import annotations

import contextlib
from typing import Any, Callable, Iterator

import torch
import torch.nn.functional as F
from torch import Tensor

from crt_core.models.base import CaptionModel, FeatureBatch, map_state
from crt_core.stage_timing import BEAM_SEARCH, SAMPLING, stage
from crt_core.tokens import BOS_ID, EOS_ID, PAD_ID


@contextlib.contextmanager
def _inference(model: CaptionModel) -> Iterator[None]:
    was_training = model.training
    model.eval()
    try:
        with torch.no_grad():   # not inference_mode: a model may lazily cache tensors it later trains with
            yield
    finally:
        model.train(was_training)


def _check_args(max_len: int, **positive: int) -> None:
    if max_len < 0:
        raise ValueError(f"max_len must be >= 0, got {max_len}")
    for name, value in positive.items():
        if value < 1:
            raise ValueError(f"{name} must be >= 1, got {value}")


def length_penalty_factor(lengths: Tensor, alpha: float) -> Tensor:
    """GNMT's length penalty lp(len) = ((5 + len) / 6)^α (Wu et al. 2016); 1 when α = 0."""
    if alpha == 0.0:
        return torch.ones_like(lengths, dtype=torch.float32)
    return ((5.0 + lengths.to(torch.float32)) / 6.0) ** alpha


def _token_by_token(model: CaptionModel, state: Any, rows: int, device: torch.device, max_len: int,
                    choose: Callable[[Tensor], Tensor], capture_attention: bool = False
                    ) -> tuple[Tensor, Tensor | None]:
    """The decoding loop greedy search and sampling share: from BOS, ``choose`` picks each next token (rows,) from
    the logits (rows, V) of the model's cached step; a finished row emits PAD; stop when every row has ended or
    after ``max_len`` words plus EOS → tokens (rows, T) [, attention (rows, T, ...) with 0 after a row ended]."""
    prev = torch.full((rows,), BOS_ID, dtype=torch.long, device=device)
    finished = torch.zeros(rows, dtype=torch.bool, device=device)
    tokens: list[Tensor] = []
    attention: list[Tensor] = []
    cache: Any = None
    for step in range(max_len + 1):
        logits, cache = model.decode_step(prev, step, state, cache)
        nxt = choose(logits).masked_fill(finished, PAD_ID)
        tokens.append(nxt)
        if capture_attention:
            if not isinstance(cache, dict) or "attention" not in cache:
                raise ValueError(f"{type(model).__name__} does not expose attention in its decoder cache")
            att = cache["attention"]
            keep = (~finished).to(att.dtype).view(rows, *([1] * (att.dim() - 1)))
            attention.append(att * keep)
        finished = finished | (nxt == EOS_ID)
        prev = nxt
        if bool(finished.all()):
            break
    return torch.stack(tokens, dim=1), (torch.stack(attention, dim=1) if capture_attention else None)


def greedy_decode(model: CaptionModel, batch: FeatureBatch, max_len: int,
                  return_attention: bool = False) -> Tensor | tuple[Tensor, Tensor]:
    """Argmax decoding with the model's cache → tokens (B, T) [, attention (B, T, ...)]."""
    _check_args(max_len)
    with _inference(model):
        state = model.encode(batch, capture_attention=return_attention)
        out, attention = _token_by_token(model, state, batch.batch_size, batch.region_feats.device, max_len,
                                         lambda logits: torch.log_softmax(logits.float(), dim=-1).argmax(dim=-1),
                                         capture_attention=return_attention)
        return (out, attention) if return_attention else out                      # (B, T) [, (B, T, ...)]


@stage(BEAM_SEARCH)
def beam_search(model: CaptionModel, batch: FeatureBatch, beam_size: int, max_len: int,
                length_penalty: float = 0.0, use_cache: bool = True, return_scores: bool = False,
                min_len: int = 0, return_all: bool = False) -> Tensor | tuple[Tensor, Tensor]:
    """Batched beam search → best beam's tokens (B, T) [, its score (B,) = log p / lp(len)].

    ``min_len`` forbids EOS before that many word tokens (0: never forbidden; used by the benchmark to force a
    fixed length). ``return_all``: every final beam, best first → tokens (B, k, T) [, scores (B, k)], where
    beam 0 is what ``return_all=False`` returns and a score is -inf for a filler beam (k larger than the
    reachable hypotheses) or an unfinished beam of a sample that has a finished one (the candidates a
    reranker may choose among are those with a finite score).
    """
    _check_args(max_len, beam_size=beam_size)
    k = beam_size
    with _inference(model):
        encoded = model.encode(batch)
        b = batch.batch_size
        device = batch.region_feats.device
        if use_cache:
            state = model.expand_state(encoded, k)                                 # B*k decoder rows
        else:
            state = map_state(encoded, lambda t: t.repeat_interleave(k, dim=0))   # (B*k, ...)
        scores = torch.full((b, k), float("-inf"), device=device)
        scores[:, 0] = 0.0                                                          # only beam 0 is live at first
        finished = torch.zeros(b, k, dtype=torch.bool, device=device)
        lengths = torch.zeros(b, k, dtype=torch.long, device=device)
        seqs = torch.full((b * k, 1), BOS_ID, dtype=torch.long, device=device)   # (B*k, 1 + t)
        row_base = (torch.arange(b, device=device) * k)[:, None]                  # (B, 1)
        cache: Any = None
        pad_row: Tensor | None = None
        any_finished = False
        for step in range(max_len + 1):
            if use_cache and step == 0:        # a sample's k beams are still identical: one row per sample
                logits, cache = model.decode_step(seqs[::k, -1], 0, encoded, None)  # (B, V)
                logits = logits.repeat_interleave(k, dim=0)                         # (B*k, V)
            elif use_cache:
                logits, cache = model.decode_step(seqs[:, -1], step, state, cache)  # (B*k, V)
            else:
                logits = model.decode_prefix(state, seqs)[:, -1]                   # (B*k, V)
            vocab = logits.shape[-1]
            logp = torch.log_softmax(logits.float(), dim=-1).view(b, k, vocab)
            if step < min_len:
                logp[..., EOS_ID] = float("-inf")
            if any_finished:                    # (skipped while no beam has finished: the same values)
                if pad_row is None:
                    pad_row = torch.full((vocab,), float("-inf"), device=device)
                    pad_row[PAD_ID] = 0.0
                logp = torch.where(finished[..., None], pad_row, logp)              # finished: PAD at no cost
                cand_len = torch.where(finished, lengths, torch.full_like(lengths, step + 1))
            else:
                cand_len = torch.full_like(lengths, step + 1)
            cand = scores[..., None] + logp                                         # (B, k, V)
            key = cand                                                              # ranking key: log p / lp
            if length_penalty != 0.0:
                key = cand / length_penalty_factor(cand_len, length_penalty)[..., None]
            _, top = key.view(b, k * vocab).topk(k, dim=-1)                         # (B, k)
            origin, tok = top // vocab, top % vocab                                 # beam of origin, new token
            scores = cand.view(b, k * vocab).gather(1, top)
            lengths = cand_len.gather(1, origin)
            finished = finished.gather(1, origin) | (tok == EOS_ID)
            flat = (row_base + origin).view(-1)                                     # (B*k,)
            seqs = torch.cat([seqs.index_select(0, flat), tok.view(-1, 1)], dim=1)
            if use_cache:                      # after step 0 the cache has one row per sample: row flat // k
                cache = model.reorder_cache(cache, flat // k if step == 0 else flat)
            any_finished = bool(finished.any())
            if any_finished and bool(finished.all()):
                break
        final = scores / length_penalty_factor(lengths, length_penalty)            # (B, k)
        real = finished & torch.isfinite(scores)          # k > reachable hypotheses leaves -inf filler beams
        final = final.masked_fill(real.any(dim=1, keepdim=True) & ~real, float("-inf"))  # prefer finished
        if return_all:
            order = final.sort(dim=1, descending=True, stable=True).indices        # (B, k), argmax first
            rows = (row_base + order).view(-1)
            out = seqs.index_select(0, rows)[:, 1:].view(b, k, -1)                 # (B, k, T)
            return (out, final.gather(1, order)) if return_scores else out
        best = final.argmax(dim=1)                                                  # (B,)
        best_rows = (row_base[:, 0] + best)
        out = seqs.index_select(0, best_rows)[:, 1:]                                # (B, T)
        if return_scores:
            return out, final.gather(1, best[:, None])[:, 0]
        return out


def _nucleus_filter(probs: Tensor, top_p: float) -> Tensor:
    """Keep the smallest set of most likely tokens whose mass reaches top_p (Holtzman et al. 2020); renormalise.
    top_p 1 keeps every token: plain sampling, with no sort (and no float-rounding cut of the tail)."""
    if top_p >= 1.0:
        return probs
    sorted_p, order = probs.sort(dim=-1, descending=True)
    mass_before = sorted_p.cumsum(dim=-1) - sorted_p
    sorted_p = sorted_p.masked_fill(mass_before >= top_p, 0.0)                   # the top token is always kept
    kept = torch.zeros_like(probs).scatter(-1, order, sorted_p)
    return kept / kept.sum(dim=-1, keepdim=True)


@stage(SAMPLING)
def sample_decode(model: CaptionModel, batch: FeatureBatch, max_len: int, top_p: float = 0.9, num: int = 1,
                  generator: torch.Generator | None = None, temperature: float = 1.0) -> Tensor:
    """Nucleus (top-p) sampling of ``num`` sentences per sample → tokens (B, num, T).

    ``generator`` must live on the batch's device (None: the global RNG); the same generator state gives the same
    samples.
    """
    _check_args(max_len, num=num)
    if not 0.0 < top_p <= 1.0:
        raise ValueError(f"top_p must be in (0, 1], got {top_p}")
    if temperature <= 0.0:
        raise ValueError(f"temperature must be > 0, got {temperature}")

    def choose(logits: Tensor) -> Tensor:
        probs = _nucleus_filter(F.softmax(logits.float() / temperature, dim=-1), top_p)
        return torch.multinomial(probs, 1, generator=generator)[:, 0]

    with _inference(model):
        state = model.expand_state(model.encode(batch), num)                        # B*num decoder rows
        out, _ = _token_by_token(model, state, batch.batch_size * num, batch.region_feats.device, max_len, choose)
        return out.view(batch.batch_size, num, -1)                                  # (B, num, T)
