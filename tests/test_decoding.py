"""Greedy, beam search (cached == full-prefix recompute, exhaustive optimum) and nucleus sampling on CRT."""
import itertools
import os
from pathlib import Path

import pytest
import torch

from tests.conftest import skip_unless_pinned_here
from crt_core.config import CRTAddOns, LSTMDecoderConfig, ModelConfig
from crt_core.data.vocab import BOS_ID, EOS_ID, PAD_ID
from crt_core.decoding.search import beam_search, greedy_decode, length_penalty_factor, sample_decode
from crt_core.models import build_model
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET, FeatureBatch

DEVICE = torch.device(os.environ.get("CRT_TEST_DEVICE", "cpu"))
FEAT = 12


def make_batch(b: int = 4, n_ctx: int = 3, seed: int = 0) -> FeatureBatch:
    g = torch.Generator().manual_seed(seed)
    r = 2 + n_ctx + 1
    xy = torch.rand(b, r, 2, generator=g) * 0.7
    boxes = torch.cat([xy, xy + 0.05 + torch.rand(b, r, 2, generator=g) * 0.2], -1)
    roles = torch.tensor([ROLE_TARGET, ROLE_DESTINATION] + [ROLE_CONTEXT] * n_ctx + [ROLE_PAD]).repeat(b, 1)
    return FeatureBatch(torch.randn(b, r, FEAT, generator=g) * 2, boxes, roles).to(DEVICE)


def make_model(vocab: int = 24, eos_bias: float = 5.0, seed: int = 0):
    torch.manual_seed(seed)
    cfg = ModelConfig(feat_dim=FEAT, d_model=32, n_heads=4, n_enc_layers=1, n_dec_layers=2, d_ff=48,
                      dropout=0.1, vocab_size=vocab)
    model = build_model(cfg).to(DEVICE)
    with torch.no_grad():
        model.generator.weight.mul_(3.0)          # peaked, untrained distributions: few near-ties
        model.generator.bias[EOS_ID] += eos_bias  # some sentences end early, some run to max_len
    return model


def sequence_logprob(model, batch, out: torch.Tensor) -> torch.Tensor:
    """Teacher-forced log p of each decoded row up to and including its EOS (all of it when unfinished)."""
    model.eval()
    with torch.no_grad():
        seq = torch.cat([torch.full_like(out[:, :1], BOS_ID), out], 1)
        logp = torch.log_softmax(model(batch, seq[:, :-1]).logits, -1).gather(2, seq[:, 1:, None])[..., 0]
    return (logp * (out != PAD_ID)).sum(1)


def check_well_formed(out: torch.Tensor, max_len: int) -> None:
    assert out.dtype == torch.long and out.dim() == 2 and out.shape[1] <= max_len + 1
    for row in out.tolist():
        if EOS_ID in row:
            i = row.index(EOS_ID)
            assert all(t == PAD_ID for t in row[i + 1:])


def test_greedy_shapes_and_mode_restored():
    model = make_model()
    model.train()
    out = greedy_decode(model, make_batch(), max_len=10)
    assert model.training
    assert out.shape[0] == 4 and out.device.type == DEVICE.type
    check_well_formed(out, 10)
    assert (out == EOS_ID).any() and not (out == EOS_ID).any(1).all()   # a mix of ended and unended


def test_beam1_equals_greedy():
    model, batch = make_model(), make_batch(b=6)
    greedy = greedy_decode(model, batch, max_len=10)
    for use_cache in (True, False):
        assert torch.equal(beam_search(model, batch, beam_size=1, max_len=10, use_cache=use_cache), greedy)


@pytest.mark.parametrize("alpha", [0.0, 0.8])
def test_cached_beam_equals_full_prefix_beam(alpha):
    model, batch = make_model(), make_batch(b=5)
    cached, s1 = beam_search(model, batch, 3, max_len=10, length_penalty=alpha, return_scores=True)
    full, s2 = beam_search(model, batch, 3, max_len=10, length_penalty=alpha, use_cache=False, return_scores=True)
    assert torch.equal(cached, full)
    torch.testing.assert_close(s1, s2, rtol=1e-4, atol=1e-4)
    check_well_formed(cached, 10)


def test_beam_scores_are_sequence_logprobs():
    model, batch = make_model(), make_batch(b=5)
    out, scores = beam_search(model, batch, 3, max_len=8, return_scores=True)
    torch.testing.assert_close(scores, sequence_logprob(model, batch, out), rtol=1e-4, atol=1e-4)
    out, scores = beam_search(model, batch, 3, max_len=8, length_penalty=1.0, return_scores=True)
    lengths = (out != PAD_ID).sum(1)
    torch.testing.assert_close(scores, sequence_logprob(model, batch, out) / length_penalty_factor(lengths, 1.0),
                               rtol=1e-4, atol=1e-4)


def test_exhaustive_beam_finds_the_best_finished_sentence():
    vocab, max_len = 6, 2
    model, batch = make_model(vocab=vocab, eos_bias=1.0), make_batch(b=2)
    out, score = beam_search(model, batch, beam_size=vocab ** (max_len + 1), max_len=max_len, return_scores=True)
    best = torch.full((2,), float("-inf"))
    for length in range(1, max_len + 2):
        for words in itertools.product([t for t in range(vocab) if t != EOS_ID], repeat=length - 1):
            seq = torch.tensor([[*words, EOS_ID]] * 2, device=DEVICE)
            best = torch.maximum(best, sequence_logprob(model, batch, seq).cpu())
    torch.testing.assert_close(score.cpu(), best, rtol=1e-4, atol=1e-4)
    assert (out == EOS_ID).any(1).all()


def test_no_beam_finishes_returns_best_unfinished():
    model, batch = make_model(eos_bias=-1e4), make_batch(b=3)
    out, scores = beam_search(model, batch, 3, max_len=5, return_scores=True)
    assert out.shape == (3, 6) and not (out == EOS_ID).any() and torch.isfinite(scores).all()
    torch.testing.assert_close(scores, sequence_logprob(model, batch, out), rtol=1e-4, atol=1e-4)
    # min_len forbids EOS early even when it is the likeliest token
    eager = make_model(eos_bias=50.0)
    assert torch.equal((beam_search(eager, batch, 2, max_len=6, min_len=4) == EOS_ID).float().argmax(1),
                       torch.full((3,), 4, device=DEVICE))


def test_length_penalty_factor():
    lengths = torch.tensor([1, 7])
    torch.testing.assert_close(length_penalty_factor(lengths, 0.0), torch.ones(2))
    torch.testing.assert_close(length_penalty_factor(lengths, 1.0), torch.tensor([1.0, 2.0]))


def test_greedy_returns_cross_attention():
    model, batch = make_model(), make_batch()
    out, att = greedy_decode(model, batch, max_len=10, return_attention=True)
    assert torch.equal(out, greedy_decode(model, batch, max_len=10))
    assert att.shape == (*out.shape, 2, 4, batch.region_feats.shape[1])        # (B, T, L, H, R)
    live = out != PAD_ID
    torch.testing.assert_close(att.sum(-1)[live], torch.ones_like(att.sum(-1)[live]))
    assert torch.all(att[..., -1] == 0) and torch.all(att[~live] == 0)


def test_nucleus_sampling():
    model, batch = make_model(), make_batch()
    gen = lambda: torch.Generator(device=DEVICE).manual_seed(7)  # noqa: E731
    a = sample_decode(model, batch, max_len=10, top_p=0.9, num=5, generator=gen())
    b = sample_decode(model, batch, max_len=10, top_p=0.9, num=5, generator=gen())
    assert a.shape[:2] == (4, 5) and torch.equal(a, b)
    check_well_formed(a.flatten(0, 1), 10)
    assert len({tuple(r) for r in a[0].tolist()}) > 1                          # samples differ
    tiny = sample_decode(model, batch, max_len=10, top_p=1e-6, num=2, generator=gen())
    greedy = greedy_decode(model, batch, max_len=10)
    for j in range(2):
        assert torch.equal(tiny[:, j], greedy)
    with pytest.raises(ValueError, match="top_p"):
        sample_decode(model, batch, max_len=5, top_p=0.0)


def test_no_hard_coded_cuda():
    root = Path(__file__).resolve().parents[1] / "crt_core"
    for rel in ("decoding/search.py", "decoding/rerank.py", "geometry.py", "models/attention.py", "models/crt.py"):
        assert "cuda" not in (root / rel).read_text(), rel


def test_cached_beam_grows_its_preallocated_cache():
    """CRT's KV cache starts at config.max_len positions and doubles when a search runs longer."""
    model, batch = make_model(eos_bias=-1e4), make_batch(b=3)
    model.config.max_len = 2
    cached, s1 = beam_search(model, batch, 3, max_len=9, return_scores=True)
    full, s2 = beam_search(model, batch, 3, max_len=9, use_cache=False, return_scores=True)
    assert cached.shape == (3, 10) and torch.equal(cached, full)
    torch.testing.assert_close(s1, s2, rtol=1e-4, atol=1e-4)
    samples = sample_decode(model, batch, max_len=9, num=2, generator=torch.Generator(device=DEVICE).manual_seed(0))
    assert samples.shape == (3, 2, 10)


def test_beam_return_all_puts_the_best_beam_first():
    model, batch = make_model(), make_batch(b=5)
    best, best_score = beam_search(model, batch, 4, max_len=10, return_scores=True)
    every, scores = beam_search(model, batch, 4, max_len=10, return_scores=True, return_all=True)
    assert every.shape[:2] == (5, 4) and torch.equal(every[:, 0], best)
    torch.testing.assert_close(scores[:, 0], best_score)
    finite = torch.isfinite(scores)
    assert (scores[:, :-1][finite[:, 1:]] >= scores[:, 1:][finite[:, 1:]]).all()       # best first


def test_plan_decoding_matches_the_pinned_outputs():
    """The plan-consistent search (crt_core.decoding.plan) and validation's decoding give, on tiny models with a
    fixed seed, exactly the token ids and sentences they gave before the search moved out of crt_core.training
    (tests/fixtures/plan_decoding_golden.json, computed at f7fd112): a pure move, no output changed."""
    import dataclasses
    import json

    from crt_core.config import DecodeConfig
    from crt_core.decoding.plan import beam_decode, plan_consistent_beam_search
    from crt_core.evaluation.identification import plan_label
    from crt_core.training.tiny import tiny_job
    from crt_core.training.validation import generate_sentences, object_queries

    golden = json.loads((Path(__file__).parent / "fixtures" / "plan_decoding_golden.json").read_text())
    skip_unless_pinned_here(golden)
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    try:
        profile, data = tiny_job(images=8, objects=4)
        torch.manual_seed(0)
        model = build_model(dataclasses.replace(profile.model, crt=CRTAddOns(spatial_plan=True),
                                                vocab_size=len(data.vocab))).eval()
        with torch.no_grad():
            model.generator.bias[data.vocab.stoi["left"]] += 0.5
        model.plan.threshold = 1e-6
        queries = object_queries(data.train)
        batch = data.store.batch(queries)
        for widen in (None, 8):
            for min_len in (0, 1):
                got = plan_consistent_beam_search(model, batch, data.vocab, 2, 12, 0.0, min_len=min_len,
                                                  widen_to=widen, plan_label=plan_label)
                want = golden["plan_consistent_beam_search"][f"widen={widen},min_len={min_len}"]
                assert [" ".join(map(str, r)) for r in got.tolist()] == want
                assert torch.equal(beam_decode(model, batch, data.vocab, 2, 12, 0.0, min_len=min_len, widen_to=widen,
                                               plan_label=plan_label), got)
        sentences = golden["generate_sentences"]
        assert generate_sentences(model, data.store, data.vocab, queries,
                                  DecodeConfig(beam_size=2, max_len=12, plan_widen_to=8),
                                  torch.device("cpu")) == sentences["generate_sentences plan"]
        with pytest.raises(ValueError, match="plan_label"):         # a plan model never decodes plan-blind
            beam_decode(model, batch, data.vocab, 2, 12)
        torch.manual_seed(0)
        plain = build_model(dataclasses.replace(profile.model, vocab_size=len(data.vocab))).eval()
        for beam, key in ((2, "generate_sentences plain"), (1, "generate_sentences plain greedy")):
            assert generate_sentences(plain, data.store, data.vocab, queries, DecodeConfig(beam_size=beam, max_len=12),
                                      torch.device("cpu")) == sentences[key]
    finally:
        torch.set_num_threads(threads)


def test_a_model_declares_what_it_reads_as_typed_attributes():
    """needs_grid, needs_source_bin and plan are CaptionModel attributes (no getattr, no branch on the method)."""
    from crt_core.models.base import CaptionModel
    from crt_core.models.spatial_plan import SpatialPlan

    base = dict(feat_dim=FEAT, d_model=16, n_heads=2, n_enc_layers=1, n_dec_layers=1, d_ff=16, vocab_size=20,
                lstm=LSTMDecoderConfig(hidden_dim=16, att_dim=16, embed_dim=16))
    for method, grid in (("crt", False), ("ort", False), ("sat", True), ("aben", True)):
        model = build_model(ModelConfig(method=method, **base))
        assert isinstance(model, CaptionModel)
        assert (model.needs_grid, model.needs_source_bin, model.plan) == (grid, False, None)
    both = build_model(ModelConfig(method="crt", crt=CRTAddOns(spatial_plan=True, source_bin=True), **base))
    assert isinstance(both.plan, SpatialPlan) and both.needs_source_bin
    assert "plan" in dict(both.named_children())                  # still a registered submodule (its weights)
