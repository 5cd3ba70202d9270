"""Decoding: one sentence (or several) per sample from any ``CaptionModel``.

    :mod:`.search`  greedy, nucleus sampling and batched, KV-cached beam search
    :mod:`.plan`    a model's own beam output: the beam that agrees with a spatial-plan model's plan
                    (``beam_decode``, ``plan_consistent_beam_search``, ``plan_consistent_choice``)
    :mod:`.rerank`  listener-reranked decoding: beam and sampled candidates re-scored by a listener

    from crt_core.decoding import beam_search
"""
from crt_core.decoding.search import beam_search, greedy_decode, sample_decode

__all__ = ["beam_search", "greedy_decode", "sample_decode"]
