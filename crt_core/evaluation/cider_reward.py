"""CIDEr-D of single sentences against fixed document frequencies: the reward of self-critical training.

:func:`crt_core.evaluation.metrics.cider_d` (pycocoevalcap's ``Cider``) takes its document frequencies from the
references of the sentences it scores, which for a training batch of 15 objects would be a different, noisy idf
every step. Self-critical sequence training (Rennie et al. 2017) scores samples with the idf of the whole
training corpus instead, as ruotianluo/self-critical.pytorch does with its precomputed ``coco-train`` document
frequencies. :class:`CiderReward` holds those frequencies (each n-gram counted once per object, over all of its
references) and computes, per sentence, exactly pycocoevalcap's CIDEr-D formula with them:

    CIDEr-D(c, S) = 10 / |S| · Σ_{s ∈ S} 1/4 Σ_{n=1..4} [Σ_g min(v_c,g, v_s,g) · v_s,g] / (‖v_c‖ ‖v_s‖)
                    · exp(−(ℓ_c − ℓ_s)² / (2σ²)),        v_g = tf_g · (log N − log max(1, df_g))

with σ = 6, N the number of objects the frequencies come from and ℓ the length counted as pycocoevalcap counts
it (bigrams). The parity test checks it against pycocoevalcap on the same references. Inputs are token lists as
:func:`crt_core.data.vocab.tokenize` gives them.
"""
from __future__ import annotations

import math
from collections import Counter
from collections.abc import Mapping, Sequence

N_MAX = 4
SIGMA = 6.0


def ngram_counts(tokens: Sequence[str], n_max: int = N_MAX) -> Counter:
    """Every n-gram (as a tuple) of n = 1..n_max with its count."""
    return Counter(tuple(tokens[i:i + n]) for n in range(1, n_max + 1) for i in range(len(tokens) - n + 1))


class CiderReward:
    """Per-sentence CIDEr-D with document frequencies fixed by ``corpus``: {object key: [reference tokens]}."""

    def __init__(self, corpus: Mapping[str, Sequence[Sequence[str]]], sigma: float = SIGMA) -> None:
        if not corpus:
            raise ValueError("CiderReward: the corpus of references is empty")
        self.sigma = sigma
        self.df: Counter = Counter()
        for refs in corpus.values():
            self.df.update(set().union(*(ngram_counts(r).keys() for r in refs)) if refs else set())
        self.log_n = math.log(float(len(corpus)))

    def _vector(self, counts: Counter) -> tuple[list[dict], list[float], int]:
        vec: list[dict] = [{} for _ in range(N_MAX)]
        norm = [0.0] * N_MAX
        length = 0
        for gram, tf in counts.items():
            n = len(gram) - 1
            value = float(tf) * (self.log_n - math.log(max(1.0, float(self.df.get(gram, 0.0)))))
            vec[n][gram] = value
            norm[n] += value * value
            if n == 1:
                length += tf                        # pycocoevalcap counts the length in bigrams
        return vec, [math.sqrt(x) for x in norm], length

    def _similarity(self, hyp: tuple, ref: tuple) -> list[float]:
        (vh, nh, lh), (vr, nr, lr) = hyp, ref
        penalty = math.exp(-((lh - lr) ** 2) / (2 * self.sigma ** 2))
        out = []
        for n in range(N_MAX):
            val = sum(min(v, vr[n].get(g, 0.0)) * vr[n].get(g, 0.0) for g, v in vh[n].items())
            if nh[n] != 0 and nr[n] != 0:
                val /= nh[n] * nr[n]
            out.append(val * penalty)
        return out

    def score(self, candidate: Sequence[str], references: Sequence[Sequence[str]]) -> float:
        """CIDEr-D (raw scale, ×10 built in, as :func:`crt_core.evaluation.metrics.cider_d`) of one sentence."""
        if not references:
            raise ValueError("CiderReward.score: no references")
        hyp = self._vector(ngram_counts(candidate))
        total = [0.0] * N_MAX
        for ref in references:
            for n, v in enumerate(self._similarity(hyp, self._vector(ngram_counts(ref)))):
                total[n] += v
        return 10.0 * (sum(total) / N_MAX) / len(references)

    def scores(self, candidates: Sequence[Sequence[str]], references: Sequence[Sequence[Sequence[str]]]
               ) -> list[float]:
        """:meth:`score` of each candidate against its own references."""
        if len(candidates) != len(references):
            raise ValueError(f"CiderReward.scores: {len(candidates)} candidates but {len(references)} reference sets")
        return [self.score(c, r) for c, r in zip(candidates, references)]
