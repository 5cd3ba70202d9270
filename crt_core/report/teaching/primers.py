"""Primers for the notebooks: the model's anatomy (which module is which equation of Kambara & Sugiura 2021,
with its parameters), one sentence scored by hand (BLEU-4's clipped n-gram matches and brevity penalty, CIDEr-D's
TF-IDF weights and its ×10 scale), and one scene decoded greedily, by beam search and by nucleus sampling.

Equation numbers are the paper's as printed (docs/design.md §1): the CRB and Λ are unnumbered, ω_G is (3), the
projections (4), the heads (7), multi-head (8), the FFN (9), the decoder (10)-(11) and the generator (12).
"""
from __future__ import annotations

import math
import re
from collections import Counter
from collections.abc import Mapping, Sequence
from typing import Any

import pandas as pd
import torch

from crt_core.config import BEAM_SIZE
from crt_core.data.vocab import tokenize
from crt_core.decoding.search import beam_search, greedy_decode, sample_decode

# (pattern on a parameter name, part, what, the paper's equation); the first match wins
ANATOMY_RULES: tuple[tuple[str, str, str, str], ...] = (
    (r"^crb\.proj\.\d+\.", "CRB", "shared region embedding f_FC (ORT: one for all regions)", "unnumbered, CRB"),
    (r"^crb\.proj\.(\w+)\.", "CRB", "f_FC of the {0} stream", "unnumbered, CRB"),
    (r"^crb\.role_embedding\.", "CRB", "role embedding (ours: tells the target from its copy in the context)",
     "not in the paper"),
    (r"^encoder\.layers\.\d+\.attn\.w_g\.", "encoder", "W_G: geometric weights ω_G per head", "(3)"),
    (r"^encoder\.layers\.\d+\.attn\.qkv\.", "encoder", "W_qe, W_ke, W_ve (ω_A, ω and h_sa, eqs. 5-7, add none)",
     "(4)"),
    (r"^encoder\.layers\.\d+\.attn\.out\.", "encoder", "W^M: the multi-head output", "(8)"),
    (r"^encoder\.layers\.\d+\.ffn\.", "encoder", "f_FFN", "(9)"),
    (r"^encoder\.", "encoder", "layer norms", "unnumbered"),
    (r"^token_embedding\.", "decoder", "word embedding of y_1:k", "(10)"),
    (r"^decoder\.\d+\.self_attn\.", "decoder", "masked self-attention over y_1:k", "(10)"),
    (r"^decoder\.\d+\.cross_attn\.", "decoder", "Q_D, K_D, V_D: cross-attention over the encoder output", "(11)"),
    (r"^decoder\.\d+\.ffn\.", "decoder", "decoder FFN", "(10)"),
    (r"^decoder", "decoder", "layer norms", "unnumbered"),
    (r"^generator\.", "generator", "f_FC of p(ŷ) = softmax(f_FC(h_g))", "(12)"),
)


def model_anatomy(model: Any) -> Any:
    """One row per (part, module kind) of ``model``: the paper's equation, how many layers share it and the
    trainable parameters, summed over layers. The rows add up to ``model.num_parameters()``; a parameter no
    rule knows (SAT, ABEN) keeps its top-level module name and "-" as equation."""
    rows: dict[tuple[str, str, str], dict[str, Any]] = {}
    for name, param in model.named_parameters():
        if not param.requires_grad:
            continue
        key = (name.split(".")[0], name.split(".")[0], "-")
        for pattern, part, what, eq in ANATOMY_RULES:
            m = re.match(pattern, name)
            if m:
                key = (part, what.format(*m.groups()), eq)
                break
        row = rows.setdefault(key, {"part": key[0], "module": key[1], "paper eq.": key[2], "layers": set(),
                                    "parameters": 0})
        layer = re.search(r"(?:layers\.|decoder\.)(\d+)\.", name)
        row["layers"].add(int(layer.group(1)) if layer else 0)
        row["parameters"] += param.numel()
    table = pd.DataFrame(list(rows.values()))
    table["layers"] = table["layers"].map(len)
    table["share %"] = 100.0 * table["parameters"] / table["parameters"].sum()
    return table


# ------------------------------------------------------------------------------------------------ BLEU-4 by hand
def _grams(tokens: Sequence[str], n: int) -> Counter:
    return Counter(tuple(tokens[i:i + n]) for i in range(len(tokens) - n + 1))


def bleu_by_hand(candidate: str, references: Sequence[str]) -> dict[str, Any]:
    """Sentence BLEU-4 (Papineni et al. 2002) worked out: per n = 1..4 the candidate's n-grams, how many match a
    reference (each clipped at its largest count in any one reference) and the precision p_n; the brevity
    penalty BP = exp(1 − r/c) when the candidate (c words) is shorter than the reference closest in length
    (r words, as pycocoevalcap's "closest"); BLEU-4 = BP · exp(¼ Σ log p_n), on the raw 0..1 scale. As
    pycocoevalcap does, each p_n is taken as (matches + 1e-15) / (n-grams + 1e-9), so a sentence with no 4-gram
    match scores a tiny positive number, not 0 (a sentence shorter than 4 words gets p_4 = 1e-6). Tokens are :func:`crt_core.data.vocab.tokenize`'s (the PTB tokenizer's conventions)."""
    cand = tokenize(candidate)
    refs = [tokenize(r) for r in references]
    if not cand or not refs:
        raise ValueError("bleu_by_hand: need a non-empty candidate and at least one reference")
    rows = []
    for n in range(1, 5):
        grams = _grams(cand, n)
        best = Counter()
        for ref in refs:
            best |= _grams(ref, n)
        matched = sum(min(c, best[g]) for g, c in grams.items())
        total = max(len(cand) - n + 1, 0)
        rows.append({"n": n, "candidate n-grams": total, "clipped matches": matched,
                     "p_n": matched / total if total else 0.0,
                     "matched": " | ".join(" ".join(g) for g in grams if best[g])})
    c = len(cand)
    r = min((abs(len(ref) - c), len(ref)) for ref in refs)[1]
    bp = 1.0 if c >= r else math.exp(1 - r / c)
    smoothed = [(row["clipped matches"] + 1e-15) / (row["candidate n-grams"] + 1e-9) for row in rows]
    bleu = bp * math.exp(sum(math.log(p) for p in smoothed) / 4)
    return {"rows": rows, "c": c, "r": r, "BP": bp, "BLEU4": bleu, "tokens": cand}


# ------------------------------------------------------------------------------------------- CIDEr-D's weights
def cider_weights(candidate: str, item_references: Sequence[str],
                  all_references: Mapping[str, Sequence[str]], top: int = 8) -> Any:
    """The TF-IDF weight CIDEr-D (Vedantam et al. 2015) gives each n-gram of ``candidate``: term frequency in the
    sentence times log(N / df), where N is the number of scored items and df how many items' references contain
    the n-gram (coco-caption computes df over the references of the split scored, as our ``score`` does). Common
    words ("move", "the", "box") weigh almost nothing; the n-grams that name this object weigh most. Returns the
    ``top`` heaviest n-grams with whether the item's references contain them."""

    n_items = len(all_references)
    df: Counter = Counter()
    for refs in all_references.values():
        seen = set()
        for ref in refs:
            toks = tokenize(ref)
            for n in range(1, 5):
                seen |= set(_grams(toks, n))
        df.update(seen)
    cand = tokenize(candidate)
    own = set()
    for ref in item_references:
        toks = tokenize(ref)
        for n in range(1, 5):
            own |= set(_grams(toks, n))
    rows = []
    for n in range(1, 5):
        for gram, tf in _grams(cand, n).items():
            idf = math.log(n_items / max(df[gram], 1))
            rows.append({"n-gram": " ".join(gram), "n": n, "tf": tf, "df (items)": df[gram], "idf": idf,
                         "tf·idf": tf * idf, "in this item's references": gram in own})
    out = pd.DataFrame(rows).sort_values("tf·idf", ascending=False, kind="stable")
    return out.head(top).reset_index(drop=True)


CIDER_SCALE_NOTE = ("CIDEr-D averages, over n = 1..4, the cosine between the candidate's and each reference's "
                    "TF-IDF vectors (clipped, with a Gaussian length penalty), averages over the references and "
                    "multiplies by 10; on the paper's ×100 scale one sentence can therefore score up to about "
                    "1000, and a sentence that repeats an object's rare words can score several hundred, while "
                    "the corpus mean stays far lower.")

SPICE_NOTE = ("SPICE parses the candidate and the references into scene graphs (objects, attributes, relations) "
              "with the Stanford CoreNLP dependency parser and scores the F1 of their tuples; without the "
              "CoreNLP jars it cannot run, and it is reported as n/a, never replaced.")


# --------------------------------------------------------------------------------------------- decoding primer
def repeated_ngrams(sentence: str, n: int = 2) -> list[str]:
    """The n-grams that occur more than once in ``sentence`` (the greedy failure "the yellow and yellow and
    yellow box" repeats "and yellow")."""
    toks = sentence.split()
    return [" ".join(g) for g, c in _grams(toks, n).items() if c > 1]


def decoding_comparison(model: Any, batch: Any, vocab: Any, max_len: int, beam_size: int = BEAM_SIZE,
                        top_p: float = 0.9, num: int = 3, seed: int = 0) -> Any:
    """One sample decoded three ways: greedy (the most probable next word each step), beam search (the
    ``beam_size`` best partial sentences kept, by total log-probability) and nucleus sampling (``num`` draws from
    the smallest word set with probability ≥ ``top_p``). Each row has the sentence, its length and the bigrams it
    repeats."""
    if batch.batch_size != 1:
        raise ValueError(f"decoding_comparison: expected a one-sample batch, got {batch.batch_size}")
    rows = [("greedy", greedy_decode(model, batch, max_len=max_len)[0].tolist()),
            (f"beam {beam_size}", beam_search(model, batch, beam_size=beam_size, max_len=max_len,
                                               min_len=1)[0].tolist())]
    gen = torch.Generator().manual_seed(seed)
    draws = sample_decode(model, batch, max_len=max_len, top_p=top_p, num=num, generator=gen)[0]   # (num, T)
    rows += [(f"nucleus p={top_p} #{k + 1}", d.tolist()) for k, d in enumerate(draws)]
    out = []
    for name, ids in rows:
        text = vocab.decode(ids)
        out.append({"decoding": name, "sentence": text, "words": len(text.split()),
                    "repeated bigrams": ", ".join(repeated_ngrams(text)) or "-"})
    return pd.DataFrame(out)
