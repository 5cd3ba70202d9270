"""Decoding: one sentence (or several) per sample from any ``CaptionModel``.

    :mod:`.search`  greedy, nucleus sampling and batched, KV-cached beam search
    :mod:`.rerank`  listener-reranked decoding: beam and sampled candidates re-scored by a listener

    from crt_core.decoding import beam_search
"""
from crt_core.decoding.search import beam_search, greedy_decode, sample_decode

__all__ = ["beam_search", "greedy_decode", "sample_decode"]
