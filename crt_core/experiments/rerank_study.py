"""Choosing λ and K for listener reranking on the valid split, and measuring what reranking buys on the test
split against plain beam search in one run (listener accuracy with the *evaluation* listener, BLEU-4 / CIDEr-D,
sentences per second).

Selection rule on valid (recorded with the grid): among the (K, λ) grid, the highest target-and-destination
accuracy of the *reranking* listener on the chosen sentences whose CIDEr-D (``metrics.fast_cider_d``) stays within
``cider_tolerance`` (relative) of plain beam search's; ties go to the smaller λ, then the smaller K. The
evaluation listener never sees valid-split decisions, so its test numbers are not tuned on.
"""
from __future__ import annotations

import dataclasses
import time
from typing import Any, Sequence

import torch

from crt_core.config import BEAM_SIZE, MAX_LEN, PLAN_WIDEN_TO
from crt_core.data.records import ref_key
from crt_core.data.splits import references_of
from crt_core.decoding.plan import beam_decode
from crt_core.decoding.rerank import (RerankConfig, listener_logprob, make_candidates, plan_agreement,
                                      rerank_decode, rerank_select, restrict_to_plan, valid_candidates)
from crt_core.evaluation.bootstrap import paired_image_bootstrap
from crt_core.evaluation.identification import identification_scores, identifies_target, plan_label
from crt_core.evaluation.metrics import fast_cider_d, score
from crt_core.evaluation.target_check import synthetic_meta
from crt_core.features.listener_batch import ListenerExample, examples_from_scenes
from crt_core.training.validation import queries_of
from crt_core.training.listener import listener_accuracy


def candidate_table(model: Any, data: Any, scenes: Sequence[Any], listener: Any, cfg: RerankConfig,
                    device: str = "cpu", batch_size: int = 64) -> dict[str, Any]:
    """Candidates of every query of ``scenes`` with speaker and listener scores: {"keys", "sentences" (B lists),
    "speaker", "listener", "listener_ok", "valid"} (tensors (B, C))."""
    samples, queries = queries_of(scenes)
    gen = torch.Generator(device=device).manual_seed(cfg.seed)
    sents, spk, lis, ok, valid = [], [], [], [], []
    for start in range(0, len(samples), batch_size):
        batch = data.store.batch(samples[start: start + batch_size]).to(device)
        cand = make_candidates(model, batch, cfg, gen)
        rows = [[data.vocab.decode(r) for r in row] for row in cand.tokens.cpu().tolist()]
        lp, good = listener_logprob(listener, rows, queries[start: start + batch_size], data.store, data.vocab)
        sents += rows
        spk.append(cand.speaker.cpu())
        lis.append(lp)
        ok.append(good)
        valid.append(restrict_to_plan(valid_candidates(rows, spk[-1]), plan_agreement(model, batch, rows, plan_label)))
    return {"keys": [s.ref_key for s in samples], "sentences": sents, "speaker": torch.cat(spk),
            "listener": torch.cat(lis), "listener_ok": torch.cat(ok), "valid": torch.cat(valid)}


def candidate_tables(model: Any, data: Any, scenes: Sequence[Any], listener: Any, base: RerankConfig,
                     ks: Sequence[int], plain_beam: int, device: str = "cpu", batch_size: int = 64
                     ) -> tuple[dict[str, Any], dict[int, dict[str, Any]]]:
    """:func:`candidate_table` for plain beam search (``plain_beam`` beams, no samples) and for every K of ``ks``
    (K beams and ``base.rerank_samples`` samples), each query decoded once: one beam search per distinct width
    and one set of nucleus samples, shared by every K (the generator is re-seeded per table in
    :func:`candidate_table`, so every K draws the same samples anyway). Returns (plain table, {K: table}), equal
    to the tables :func:`candidate_table` builds one by one (``tests/test_rerank.py`` pins it)."""
    samples, queries = queries_of(scenes)
    gen = torch.Generator(device=device).manual_seed(base.seed)
    widths = sorted({plain_beam, *ks})
    cols: dict[Any, dict[str, list]] = {key: {"sents": [], "spk": [], "lis": [], "ok": [], "valid": []}
                                        for key in ("plain", *ks)}
    for start in range(0, len(samples), batch_size):
        batch = data.store.batch(samples[start: start + batch_size]).to(device)
        chunk_queries = queries[start: start + batch_size]
        parts = {k: make_candidates(model, batch, dataclasses.replace(base, rerank_candidates=k, rerank_samples=0))
                 for k in widths}                                                  # one beam search per width
        if base.rerank_samples:                                                    # one set of samples for every K
            parts["samples"] = make_candidates(model, batch, dataclasses.replace(base, rerank_candidates=0), gen)
        texts = {name: [[data.vocab.decode(r) for r in row] for row in part.tokens.cpu().tolist()]
                 for name, part in parts.items()}
        for key in ("plain", *ks):
            names = [plain_beam] if key == "plain" else [key] + (["samples"] if "samples" in parts else [])
            rows = [sum(per_query, []) for per_query in zip(*(texts[n] for n in names))]
            spk = torch.cat([parts[n].speaker.cpu() for n in names], dim=1)
            lp, good = listener_logprob(listener, rows, chunk_queries, data.store, data.vocab)
            c = cols[key]
            c["sents"] += rows
            c["spk"].append(spk)
            c["lis"].append(lp)
            c["ok"].append(good)
            c["valid"].append(restrict_to_plan(valid_candidates(rows, spk), plan_agreement(model, batch, rows,
                                                                                          plan_label)))
    keys = [s.ref_key for s in samples]
    tables = {key: {"keys": keys, "sentences": c["sents"], "speaker": torch.cat(c["spk"]),
                    "listener": torch.cat(c["lis"]), "listener_ok": torch.cat(c["ok"]),
                    "valid": torch.cat(c["valid"])} for key, c in cols.items()}
    return tables.pop("plain"), tables


def _choose(table: dict[str, Any], lam: float) -> tuple[dict[str, str], float]:
    """Chosen sentence per key and the reranking listener's both-right share (×100) on them."""
    idx = rerank_select(table["speaker"], table["listener"], table["valid"], lam)[:, 0]
    preds = {k: row[j] for k, row, j in zip(table["keys"], table["sentences"], idx.tolist())}
    acc = 100.0 * float(table["listener_ok"].gather(1, idx[:, None]).float().mean())
    return preds, acc


def tune_rerank(model: Any, data: Any, listener: Any, base: RerankConfig, ks: Sequence[int] = (3, 5, 8),
                lambdas: Sequence[float] = (0.0, 0.5, 1.0, 2.0, 4.0), plain_beam: int = 3,
                cider_tolerance: float = 0.1, device: str = "cpu") -> tuple[RerankConfig, list[dict[str, Any]]]:
    """The grid on the valid split → (chosen config, grid rows). Plain beam search (size ``plain_beam``) is the
    CIDEr-D reference of the selection rule (module docstring)."""
    refs = references_of(data.valid)
    plain, tables = candidate_tables(model, data, data.valid, listener, base, ks, plain_beam, device)
    plain_preds, plain_acc = _choose(plain, 0.0)
    plain_cider = fast_cider_d(plain_preds, refs)["CIDEr-D"]
    rows = [{"K": plain_beam, "lambda": None, "plain_beam": True, "valid_CIDEr-D": plain_cider,
             "valid_rerank_listener_both": plain_acc}]
    best = None
    for k in ks:
        table = tables[k]
        for lam in lambdas:
            preds, acc = _choose(table, lam)
            cider = fast_cider_d(preds, refs)["CIDEr-D"]
            ok = cider >= (1.0 - cider_tolerance) * plain_cider
            rows.append({"K": k, "lambda": lam, "plain_beam": False, "valid_CIDEr-D": cider,
                         "valid_rerank_listener_both": acc, "within_cider_tolerance": ok})
            if ok and (best is None or acc > best[0] + 1e-9):
                best = (acc, k, lam)
    if best is None:           # nothing within the tolerance: no reranking weight
        best = (plain_acc, plain_beam, 0.0)
    return dataclasses.replace(base, rerank_candidates=best[1], rerank_lambda=best[2]), rows


def unique_identification_gain(reranked: dict[str, str], plain: dict[str, str], scenes: Sequence[Any]
                               ) -> dict[str, Any]:
    """Shares (×100) of look-alike targets that each decoding identifies uniquely in the scene
    (:mod:`crt_core.evaluation.identification`), the references' share, and the reranked − plain difference with
    a 95% paired bootstrap interval over test images (:mod:`crt_core.evaluation.bootstrap`); ``hits`` holds the
    per-key 0/100 outcomes of both decodings (pooled over seeds by the claims table)."""

    looks = {ref_key(s.image_file, i): (s, i) for s in scenes for i, o in enumerate(s.objects)
             if (synthetic_meta(o.extra) or {}).get("ambiguous")}
    if not looks:
        return {"status": "n/a: no look-alike targets with synthetic metadata"}
    hit = {name: {k: 100.0 * bool(identifies_target(preds[k], *looks[k])) for k in looks if k in preds}
           for name, preds in (("reranked", reranked), ("plain", plain))}
    boot = paired_image_bootstrap(hit["reranked"], hit["plain"])
    refs = identification_scores({k: plain[k] for k in looks if k in plain}, scenes)
    return {"targets": len(looks), "plain_share": sum(hit["plain"].values()) / len(hit["plain"]),
            "reranked_share": sum(hit["reranked"].values()) / len(hit["reranked"]),
            "reference_share": refs["unique_id_reference_share"], "diff": boot["diff"],
            "ci95": [boot["low"], boot["high"]], "n_images": boot["n_images"],
            "holds": boot["low"] > 0, "hits": hit}


def compare_on_test(model: Any, data: Any, rerank_listener: Any, eval_listener: Any, cfg: RerankConfig,
                    plain_beam: int = BEAM_SIZE, max_len: int = MAX_LEN, device: str = "cpu", batch_size: int = 64,
                    spice: str = "off", score_fn: Any = None, plan_widen_to: int | None = PLAN_WIDEN_TO
                    ) -> dict[str, Any]:
    """Plain beam search vs reranked decoding on the test split, timed in the same run: per decoding the
    evaluation listener's accuracies, BLEU-4 and CIDEr-D (``metrics.score``; every metric of ``score_fn``
    when given), sentences/s; ``out["predictions"]`` holds both decodings ({"plain beam"|"reranked": {key:
    sentence}}). For a spatial-plan model "plain beam" is the run's own decoding, the plan-consistent beam
    search (widened to ``plan_widen_to`` beams where no beam agrees, as ``decode.plan_widen_to``)."""

    samples, queries = queries_of(data.test)
    refs = references_of(data.test)
    out: dict[str, Any] = {"n": len(samples)}
    decoded: dict[str, dict[str, str]] = {}
    for name in ("plain beam", "reranked"):
        preds: dict[str, str] = {}
        gen = torch.Generator(device=device).manual_seed(cfg.seed)
        t0 = time.perf_counter()
        for start in range(0, len(samples), batch_size):
            chunk = samples[start: start + batch_size]
            batch = data.store.batch(chunk).to(device)
            if name == "plain beam":                                                    # the run's own decoding
                toks = beam_decode(model, batch, data.vocab, plain_beam, max_len, cfg.length_penalty,
                                   widen_to=plan_widen_to, plan_label=plan_label)
                sents = [data.vocab.decode(r) for r in toks.cpu().tolist()]
            else:
                sents = [e["sentences"][0] for e in rerank_decode(model, batch, queries[start: start + batch_size],
                                                                  data.store, data.vocab, rerank_listener, cfg,
                                                                  generator=gen, plan_label=plan_label)]
            preds.update({s.ref_key: t for s, t in zip(chunk, sents)})
        seconds = time.perf_counter() - t0
        examples = [ListenerExample(q.image_file, q.target, q.dest, preds[s.ref_key]) for s, q in zip(samples, queries)]
        acc = listener_accuracy(eval_listener, examples, data.store, data.vocab)
        result = (score_fn(preds, refs) if score_fn is not None
                  else score(preds, refs, spice=spice, metrics=("BLEU4", "CIDEr-D")))
        metrics = {**result, "spice_status": getattr(result, "spice_status", None)}
        out[name] = {"seconds": round(seconds, 3), "sentences_per_s": round(len(samples) / seconds, 2),
                     "eval_listener_target_accuracy": acc["target_accuracy"],
                     "eval_listener_dest_accuracy": acc["dest_accuracy"],
                     "eval_listener_both_accuracy": acc["both_accuracy"], **metrics,
                     "examples": {k: preds[k] for k in list(preds)[:5]}}
        decoded[name] = preds
    out["predictions"] = decoded
    out["unique_identification"] = unique_identification_gain(decoded["reranked"], decoded["plain beam"], data.test)
    out["reference_ceiling"] = listener_accuracy(eval_listener, examples_from_scenes(data.test), data.store,
                                                 data.vocab)
    return out


def rerank_example(model: Any, data: Any, scenes: Sequence[Any], listener: Any, cfg: RerankConfig,
                   device: str = "cpu", batch_size: int = 64) -> dict[str, Any]:
    """One look-alike target for teaching: the first test object with a look-alike in its scene (synthetic
    metadata) whose reranked choice differs from beam search's first beam (else the first look-alike at all).
    Returns {"image_file", "object_index", "dest", "changed", "candidates": [{"sentence", "source", "speaker",
    "listener", "combined", "valid", "chosen", "beam_rank"}]} or {"status": reason} without look-alikes."""
    samples, queries = queries_of(scenes)
    by_name = {s.image_file: s for s in scenes}
    looks = [i for i, s in enumerate(samples)
             if (synthetic_meta(by_name[s.image_file].objects[s.object_index].extra) or {}).get("ambiguous")]
    if not looks:
        return {"status": "n/a: no look-alike targets with synthetic metadata"}
    first = None
    for start in range(0, len(looks), batch_size):
        idx = looks[start: start + batch_size]
        batch = data.store.batch([samples[i] for i in idx]).to(device)
        entries = rerank_decode(model, batch, [queries[i] for i in idx], data.store, data.vocab, listener, cfg,
                                keep_candidates=True, plan_label=plan_label)
        for i, entry in zip(idx, entries):
            cands = entry["candidates"]
            for rank, c in enumerate(cands):
                c["beam_rank"] = rank + 1 if c["source"] == "beam" else None
            out = {"image_file": samples[i].image_file, "object_index": samples[i].object_index,
                   "dest": queries[i].dest, "changed": entry["sentences"][0] != cands[0]["sentence"],
                   "candidates": cands}
            if out["changed"]:
                return out
            first = first or out
    return first
