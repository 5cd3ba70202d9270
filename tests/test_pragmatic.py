"""The speaker as its own listener (crt_core.decoding.pragmatic): parity with the slow teacher-forced scorer, the
normalisation over the scene's objects, and reranking that prefers the sentence only the target fits."""

import pytest
import torch

from crt_core.config import ModelConfig
from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.decoding.pragmatic import candidate_logprobs, pragmatic_scores, speaker_listener_logprob
from crt_core.decoding.rerank import Query, speaker_logprob
from crt_core.features.regions import assemble_regions, stack_batch
from crt_core.models.crt import CRTModel
from crt_core.tokens import EOS_ID, PAD_ID

FEAT = 8


class TinyStore:
    """Two images of 3 and 2 objects; each object's feature is its own random vector."""

    def __init__(self) -> None:
        g = torch.Generator().manual_seed(0)
        self.scenes = {}
        self.feats = {}
        for name, n in (("a.jpg", 3), ("b.jpg", 2)):
            self.scenes[name] = Scene(name, [SceneObject(BBox(10 * i, 10, 8, 8), "A", ["x"]) for i in range(n)])
            self.feats[name] = torch.randn(n, FEAT, generator=g)
        self.bin = torch.randn(4, FEAT, generator=g)

    def object_regions(self, image_file, object_index, dest):
        f = self.feats[image_file]
        boxes = torch.tensor([[0.1 * i, 0.1, 0.1 * i + 0.08, 0.18] for i in range(len(f))])
        d = "ABCD".index(dest)
        return assemble_regions(f[object_index], boxes[object_index], self.bin[d],
                                torch.tensor([0.5, 0.5, 0.9, 0.9]), f, boxes, 6)


def _model() -> CRTModel:
    torch.manual_seed(0)
    cfg = ModelConfig(feat_dim=FEAT, d_model=16, n_heads=2, n_enc_layers=1, n_dec_layers=1, d_ff=32, dropout=0.0,
                      vocab_size=12, max_regions=6)
    return CRTModel(cfg).eval()


def _candidates(b: int, c: int) -> torch.Tensor:
    g = torch.Generator().manual_seed(1)
    tok = torch.randint(4, 12, (b, c, 5), generator=g)
    tok[:, :, 3] = EOS_ID
    tok[:, :, 4] = PAD_ID
    tok[:, 1, 2], tok[:, 1, 3] = EOS_ID, PAD_ID        # a shorter candidate
    tok[0, 2, 3] = 5                                    # one without EOS
    return tok


def test_candidate_logprobs_match_the_slow_teacher_forced_scorer():
    model, store = _model(), TinyStore()
    batch = stack_batch([store.object_regions("a.jpg", i, "B") for i in range(3)])
    tok = _candidates(3, 3)
    fast = candidate_logprobs(model, batch, tok)
    slow = speaker_logprob(model, batch, tok, length_penalty=0.0)
    assert torch.isinf(fast[0, 2]) and torch.isinf(slow[0, 2])
    finite = torch.isfinite(slow)
    assert torch.allclose(fast[finite], slow[finite], atol=1e-5)


def test_the_speaker_listener_is_a_distribution_over_the_scenes_objects():
    model, store = _model(), TinyStore()
    queries = [Query("a.jpg", 1, "B"), Query("b.jpg", 0, "C")]
    tok = _candidates(2, 3)
    lp, picks = speaker_listener_logprob(model, store, queries, tok, rows_per_batch=2)   # batches cut mid-query
    for qi, q in enumerate(queries):
        n = len(store.scenes[q.image_file].objects)
        rows = stack_batch([store.object_regions(q.image_file, j, q.dest) for j in range(n)])
        every = candidate_logprobs(model, rows, tok[qi:qi + 1].expand(n, -1, -1))       # (n, C)
        for c in range(3):
            if not torch.isfinite(every[q.target, c]):
                assert torch.isinf(lp[qi, c]) and not picks[qi, c]
                continue
            expected = every[q.target, c] - torch.logsumexp(every[:, c], 0)
            assert lp[qi, c] == pytest.approx(float(expected), abs=1e-5)
            assert bool(picks[qi, c]) == (int(every[:, c].argmax()) == q.target)
            assert float(lp[qi, c]) <= 0.0
    with pytest.raises(ValueError, match="queries"):
        speaker_listener_logprob(model, store, queries[:1], tok)


def test_pragmatic_scores_trade_the_speaker_against_the_listener():
    speaker = torch.tensor([[-2.0, -3.0]])                 # the speaker prefers candidate 0 ...
    listener = torch.log(torch.tensor([[0.5, 0.95]]))      # ... which fits a look-alike as well as the target
    ones = torch.ones_like(speaker)
    assert pragmatic_scores(speaker, ones, listener, 0.0).argmax().item() == 0
    assert pragmatic_scores(speaker, ones, listener, 2.0).argmax().item() == 1
    lengths = torch.tensor([[4.0, 9.0]])
    assert torch.allclose(pragmatic_scores(speaker, lengths, listener, 0.0, length_penalty=0.0), speaker)
