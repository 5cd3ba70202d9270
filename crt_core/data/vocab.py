"""Tokenizer and vocabulary.

Tokenisation follows the PTB tokenisation that the metrics apply (pycocoevalcap's PTBTokenizer): lower case,
clitics split off (``it's`` → ``it 's``, ``don't`` → ``do n't``) and punctuation dropped, so what the model learns
to emit is what the scorer compares.
"""
from __future__ import annotations

import json
import re
from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Iterable, Sequence

import torch
from torch import Tensor

from crt_core.config import MAX_LEN
from crt_core.paths import atomic_write_text
from crt_core.tokens import BOS, BOS_ID, EOS, EOS_ID, PAD, PAD_ID, SPECIALS, UNK, UNK_ID  # noqa: F401 (re-exported)

# Punctuation tokens that pycocoevalcap's PTBTokenizer removes after tokenising.
PTB_PUNCTUATION = {"''", "'", "``", "`", "-lrb-", "-rrb-", "-lcb-", "-rcb-", ".", "?", "!", ",", ":", "-", "--",
                   "...", ";"}
_CLITIC = re.compile(r"(n't|'s|'re|'ve|'ll|'d|'m)\b")
# Letters and digits of any script (accents kept: "café" is one token, as PTBTokenizer keeps it); CJK characters,
# written without spaces, stay one token each (as before); anything else is one character.
_L = r"[^\W_\u3040-\u30ff\u3400-\u9fff\uf900-\ufaff\uac00-\ud7af]"
_WORD = re.compile(rf"n't|{_L}+(?:[-/]{_L}+)*|'{_L}+|\S")


def tokenize(text: str) -> list[str]:
    """Lower-case PTB-style tokens with punctuation removed."""
    text = text.lower().replace("\u2019", "'")
    text = _CLITIC.sub(r" \1", text)
    tokens = _WORD.findall(text)
    return [t for t in tokens if t not in PTB_PUNCTUATION and not re.fullmatch(r"[^\w']", t)]


def detokenize(tokens: Iterable[str]) -> str:
    """Join tokens into a sentence; clitics are re-attached (``do n't`` → ``don't``)."""
    out = ""
    for tok in tokens:
        if out and (tok.startswith("'") or tok == "n't"):
            out += tok
        else:
            out += (" " if out else "") + tok
    return out


@dataclass
class Vocabulary:
    """Token ↔ id maps with the four special tokens first."""

    itos: list[str]
    min_freq: int = 1
    max_len: int = MAX_LEN
    counts: dict[str, int] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if tuple(self.itos[:4]) != SPECIALS:
            raise ValueError(f"vocabulary must start with {SPECIALS}, got {self.itos[:4]}")
        self.stoi = {t: i for i, t in enumerate(self.itos)}

    def __len__(self) -> int:
        return len(self.itos)

    @classmethod
    def build(cls, sentences: Iterable[str], min_freq: int = 1, max_len: int = MAX_LEN) -> "Vocabulary":
        counts = Counter(tok for s in sentences for tok in tokenize(s))
        words = sorted((w for w, c in counts.items() if c >= min_freq), key=lambda w: (-counts[w], w))
        return cls(list(SPECIALS) + words, min_freq=min_freq, max_len=max_len, counts=dict(counts))

    def encode(self, sentence: str) -> tuple[list[int], bool]:
        """[BOS] tokens [EOS] ids, truncated to ``max_len`` tokens; returns (ids, was_truncated)."""
        toks = tokenize(sentence)
        truncated = len(toks) > self.max_len
        ids = [self.stoi.get(t, UNK_ID) for t in toks[: self.max_len]]
        return [BOS_ID] + ids + [EOS_ID], truncated

    def decode(self, ids: Iterable[int]) -> str:
        """Ids → sentence, stopping at EOS and skipping PAD/BOS."""
        words = []
        for i in ids:
            i = int(i)
            if i == EOS_ID:
                break
            if i in (PAD_ID, BOS_ID):
                continue
            words.append(self.itos[i] if 0 <= i < len(self.itos) else UNK)
        return detokenize(words)

    def coverage(self, sentences: Iterable[str]) -> dict[str, float]:
        """Share of tokens out of vocabulary and number of truncated sentences."""
        n_tok = n_unk = n_trunc = n = 0
        for s in sentences:
            toks = tokenize(s)
            n += 1
            n_tok += len(toks)
            n_unk += sum(t not in self.stoi for t in toks)
            n_trunc += len(toks) > self.max_len
        return {"sentences": n, "tokens": n_tok, "oov_rate": n_unk / max(n_tok, 1), "truncated": n_trunc}

    def save(self, path: str | Path) -> None:
        """Atomically (a reader in another process never sees a half-written file)."""
        atomic_write_text(path, json.dumps({"itos": self.itos, "min_freq": self.min_freq, "max_len": self.max_len,
                                            "counts": self.counts}, indent=0, sort_keys=True))

    @classmethod
    def load(cls, path: str | Path) -> "Vocabulary":
        d = json.loads(Path(path).read_text(encoding="utf-8"))
        return cls(d["itos"], min_freq=d["min_freq"], max_len=d["max_len"], counts=d.get("counts", {}))


def encode_instructions(vocab: Vocabulary, sentences: Sequence[str]) -> Tensor:
    """Sentences → (N, L) long ids ``BOS w_1..w_n EOS`` right-padded with PAD_ID to the longest (L ≥ 2)."""
    if not sentences:
        raise ValueError("encode_instructions: no sentences")
    encoded = [vocab.encode(s)[0] for s in sentences]
    out = torch.full((len(encoded), max(len(e) for e in encoded)), PAD_ID, dtype=torch.long)
    for i, ids in enumerate(encoded):
        out[i, : len(ids)] = torch.tensor(ids, dtype=torch.long)
    return out
