"""The spatial plan (model.crt.spatial_plan, ours): labels read from the reference's text, the plan on BOS in the
cached and the full-prefix decoder alike, the head trained by its own loss, and the labelled training batches."""
from types import SimpleNamespace

import pytest
import torch

from crt_core.config import CRTAddOns, ModelConfig
from crt_core.data.records import BBox, Sample, Scene, SceneObject
from crt_core.decoding.search import beam_search
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET, FeatureBatch
from crt_core.models.crt import CRTModel
from crt_core.models.spatial_plan import plan_rows
from crt_core.tokens import BOS_ID
from crt_core.training.labelled_batches import LabelledStore, labelled_store, plan_label

FEAT = 16


def _model(streams: tuple[str, ...] = ModelConfig.streams, **crt) -> CRTModel:
    """A small CRT with the spatial plan and the add-on fields ``crt``."""
    torch.manual_seed(0)
    cfg = ModelConfig(feat_dim=FEAT, d_model=32, n_heads=2, n_enc_layers=1, n_dec_layers=2, d_ff=64, dropout=0.0,
                      vocab_size=20, max_regions=6, max_len=7, streams=streams,
                      crt=CRTAddOns(spatial_plan=True, **crt))
    return CRTModel(cfg).eval()


def _batch(b: int = 2) -> FeatureBatch:
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(b, 6, FEAT, generator=g)
    xy = torch.rand(b, 6, 2, generator=g) * 0.6
    boxes = torch.cat([xy, xy + 0.2], -1)
    roles = torch.tensor([ROLE_TARGET, ROLE_DESTINATION, ROLE_CONTEXT, ROLE_CONTEXT, ROLE_CONTEXT, ROLE_PAD]).repeat(b, 1)
    return FeatureBatch(feats, boxes, roles)


@pytest.mark.parametrize("sentence, label", [
    ("Move the left red can to the top right box.", 1),                       # position
    ("Pick up the red can next to the blue cup and put it in the lower left box.", 1),   # neighbour
    ("Move the red can in the top left box to the bottom right box.", 1),      # source bin
    ("Move the red can to the top left box.", 0),                              # only the destination
    ("Put it over there.", 0),                                                 # no target named
])
def test_plan_labels_are_read_from_the_text(sentence, label):
    assert plan_label(sentence) == label


def test_the_plan_on_bos_is_the_same_in_the_cached_and_the_full_prefix_decoder():
    model, batch = _model(), _batch()
    batch.plan_labels = torch.tensor([1, 0])
    state = model.encode(batch)
    assert state["plan"].tolist() == [1, 0]
    tokens = torch.randint(4, 20, (2, 5))
    tokens[:, 0] = BOS_ID
    full = model.decode_prefix(state, tokens)
    cache, steps = None, []
    for t in range(5):
        logits, cache = model.decode_step(tokens[:, t], t, state, cache)
        steps.append(logits)
    assert torch.allclose(torch.stack(steps, 1), full, atol=1e-5)
    other = FeatureBatch(batch.region_feats, batch.region_boxes, batch.region_roles, plan_labels=torch.tensor([0, 0]))
    flipped = model.decode_prefix(model.encode(other), tokens)
    assert not torch.allclose(flipped[0], full[0], atol=1e-4)    # sample 0's plan changed: its words change
    assert torch.allclose(flipped[1], full[1], atol=1e-6)        # sample 1's did not


def test_without_labels_the_head_decides_and_beam_rows_follow_their_sample():
    model, batch = _model(), _batch()
    state = model.encode(batch)
    assert state["plan"].tolist() == (state["plan_logit"] > 0).long().tolist()
    assert plan_rows(torch.tensor([1, 0]), 6).tolist() == [1, 1, 1, 0, 0, 0]
    with pytest.raises(ValueError, match="rows"):
        plan_rows(torch.tensor([1, 0]), 5)
    together = beam_search(model, batch, beam_size=3, max_len=7)
    alone = [beam_search(model, batch.index_select(torch.tensor([i])), beam_size=3, max_len=7) for i in range(2)]
    for i in range(2):
        n = alone[i].shape[1]
        assert together[i, :n].tolist() == alone[i][0].tolist()


def test_the_plan_head_is_trained_by_its_loss_through_the_encoder():
    model = _model().train()
    batch = _batch()
    tokens = torch.randint(4, 20, (2, 5))
    assert float(model(batch, tokens).aux_loss.detach()) == 0.0          # no labels, no plan loss
    batch.plan_labels = torch.tensor([1, 0])
    out = model(batch, tokens)
    assert float(out.aux_loss.detach()) > 0
    out.aux_loss.backward()
    assert model.plan.head[0].weight.grad.abs().sum() > 0
    assert model.crb.proj["target"][0].weight.grad.abs().sum() > 0       # it shapes the encoder too
    with pytest.raises(ValueError, match="target stream"):
        _model(streams=("context",))
    with pytest.raises(ValueError, match="plan_labels"):
        model.encode(FeatureBatch(batch.region_feats, batch.region_boxes, batch.region_roles,
                                  plan_labels=torch.tensor([1, 0, 1])))


class _Store:
    def __init__(self) -> None:
        self.images = {"a.jpg": SimpleNamespace(object_boxes=torch.tensor([[0.0, 0.0, 0.2, 0.2],
                                                                           [0.5, 0.5, 0.7, 0.7]]))}

    def __contains__(self, name):
        return name in self.images

    def batch(self, samples):
        b = _batch(len(samples))
        b.region_boxes[:, 0] = torch.tensor([0.0, 0.0, 0.2, 0.2])
        b.region_boxes[:, 2] = torch.tensor([0.5, 0.5, 0.7, 0.7])
        return b


def test_labelled_batches_carry_the_plan_of_the_instruction_they_teach():
    scene = Scene("a.jpg", [SceneObject(BBox(0, 0, 2, 2), "A", ["Move the red can to the top left box.",
                                                              "Move the left red can to the top left box."]),
                            SceneObject(BBox(5, 5, 2, 2), "B", ["Move the blue cup to the top left box."])])
    store = LabelledStore(_Store(), [scene], kinds=True, plans=True)
    out = store.batch([Sample("a.jpg", 0, 0), Sample("a.jpg", 0, 1)])
    assert out.plan_labels.tolist() == [0, 1]
    assert out.region_kinds.shape == (2, 6) and out.region_kinds[0, 2] != out.region_kinds[0, 0]
    with pytest.raises(KeyError, match="out of range"):
        store.batch([Sample("a.jpg", 0, 5)])
    with pytest.raises(KeyError, match="b.jpg"):
        store.batch([Sample("b.jpg", 0, 0)])
    plain = ModelConfig()
    raw = _Store()
    assert labelled_store(raw, [scene], plain) is raw                    # the faithful runs' batches are unchanged


def test_the_plan_threshold_is_chosen_on_the_references_own_labels():
    from crt_core.training.labelled_batches import plan_threshold_on_valid
    scene = Scene("a.jpg", [SceneObject(BBox(0, 0, 2, 2), "A", ["Move the red can to the top left box.",
                                                              "Move the left red can to the top left box.",
                                                              "Take the red can next to the blue cup."]),
                            SceneObject(BBox(5, 5, 2, 2), "B", ["Move the blue cup to the top left box."])])

    class Varied(_Store):              # each sample its own features, so the head's probabilities differ
        def batch(self, samples):
            b = _batch(len(samples))
            b.region_feats = b.region_feats + torch.arange(len(samples)).float()[:, None, None]
            return b

    got = plan_threshold_on_valid(_model(), Varied(), [scene])
    assert 0.0 < got["threshold"] < 1.0 and got["references"] == 4 and got["with_spatial"] == 2
    assert 0.5 <= got["balanced_accuracy"] <= 1.0
    model = _model()
    model.plan.threshold = 0.999999
    assert model.encode(_batch())["plan"].sum() == 0          # nothing is that sure: no plan
    with pytest.raises(ValueError, match="need both"):
        plan_threshold_on_valid(_model(), Varied(), [Scene("a.jpg", [scene.objects[1]])])
    with pytest.raises(ValueError, match="no spatial plan"):
        plan_threshold_on_valid(CRTModel(ModelConfig(feat_dim=FEAT, d_model=32, n_heads=2, vocab_size=20)),
                                Varied(), [scene])
    with pytest.raises(ValueError, match="plan_threshold"):
        _model(plan_threshold=1.0)


def test_a_plan_run_stores_the_threshold_chosen_on_valid_in_its_best_checkpoint(tmp_path):
    import dataclasses

    from crt_core.training import TrainOptions, train_run
    from crt_core.training.checkpoint import load_checkpoint
    from crt_core.training.tiny import tiny_job, tiny_score

    profile, data = tiny_job(images=8, objects=4)
    for scene in data.train + data.valid:          # half the objects get a spatial reference beside a plain one
        for j, obj in enumerate(scene.objects[::2]):
            obj.instructions[1] = obj.instructions[0].replace("move the ", "move the left ", 1)
    profile.model = dataclasses.replace(profile.model, crt=CRTAddOns(spatial_plan=True))
    profile.train = dataclasses.replace(profile.train, epochs={m: 1 for m in profile.train.epochs})
    summary = train_run(profile, "crt", None, 0, tmp_path / "run", data,
                        options=TrainOptions(progress=False, device="cpu", score_fn=tiny_score))
    chosen = summary["plan_threshold_valid"]
    assert chosen["with_spatial"] > 0 and 0.0 < chosen["threshold"] < 1.0
    ckpt = load_checkpoint(tmp_path / "run" / "best.pt")
    assert ckpt["config"]["model"]["crt"]["plan_threshold"] == chosen["threshold"]


def test_with_relations_the_plan_head_also_reads_the_look_alike_score():
    model = _model(relations="cosine")
    assert model.plan.extra == 1 and model.plan.head[0].in_features == 32 + 1
    state = model.encode(_batch())
    assert state["plan_logit"].shape == (2,)
    with pytest.raises(ValueError, match="beside the target slot"):
        model.plan.logit(torch.zeros(2, 32))
    assert _model().plan.extra == 0


def test_a_plan_head_on_the_score_alone_reads_nothing_of_the_target_slot():
    model = _model(relations="cosine", plan_inputs="score")
    assert sum(p.numel() for p in model.plan.head.parameters()) == 2          # a logistic regression on the score
    score = torch.tensor([[0.2], [0.9]])
    a = model.plan.logit(torch.zeros(2, 32), score)
    b = model.plan.logit(torch.randn(2, 32), score)
    assert torch.equal(a, b)
    with torch.no_grad():
        model.plan.head.weight.fill_(-3.0)                                     # the stored parameter may be < 0,
    a = model.plan.logit(torch.zeros(2, 32), score)
    slope = torch.nn.functional.softplus(torch.tensor(-3.0)).item()            # the slope never is
    assert (a[1] - a[0]).item() == pytest.approx(0.7 * slope, rel=1e-5) and slope > 0
    assert model.encode(_batch())["plan_logit"].shape == (2,)
    with pytest.raises(ValueError, match="plan_inputs='score' reads the look-alike score"):
        _model(plan_inputs="score")
    with pytest.raises(ValueError, match="model.crt.plan_inputs must be one of"):
        _model(relations="cosine", plan_inputs="both")


def test_the_rate_rule_plans_as_often_as_the_references_and_the_balanced_rule_may_not():
    from crt_core.training.labelled_batches import choose_plan_threshold
    probs = [0.1, 0.2, 0.3, 0.4, 0.8, 0.9]
    labels = [False, True, False, False, True, True]                  # half the references carry one
    rate = choose_plan_threshold(probs, labels, "rate")
    assert rate["threshold"] == 0.3 and rate["planned_share"] == 0.5 == rate["labelled_share"]
    assert rate["balanced_accuracy"] == pytest.approx(2 / 3)
    balanced = choose_plan_threshold(probs, labels, "balanced")
    assert balanced["threshold"] == 0.4 and balanced["balanced_accuracy"] == pytest.approx(5 / 6)
    assert rate["auc"] == balanced["auc"] == pytest.approx(7 / 9)
    with pytest.raises(ValueError, match="rule must be one of"):
        choose_plan_threshold(probs, labels, "youden")
    with pytest.raises(ValueError, match=r"\(5,\) probabilities for \(6,\) labels"):
        choose_plan_threshold(probs[:5], labels)
    with pytest.raises(ValueError, match="non-finite"):
        choose_plan_threshold([float("nan"), *probs[1:]], labels)


def test_a_plan_models_beam_output_honours_its_plan():
    from crt_core.decoding.plan import plan_consistent_choice
    from crt_core.evaluation.identification import plan_label
    beams = [["move the red can to the top left box.", "move the left red can to the top left box."],
             ["move the left red can to the top left box.", "move the red can to the top left box."],
             ["move the red can to the top left box."]]
    assert plan_consistent_choice(beams, [1, 0, 1], plan_label) == [1, 1, 0]   # the first that agrees; none: the best
    assert plan_consistent_choice(beams[:1], [0], plan_label) == [0]
    with pytest.raises(ValueError, match="3 samples of candidates, 2 plans"):
        plan_consistent_choice(beams, [1, 0], plan_label)


def test_generate_sentences_gives_a_plan_model_the_beam_that_agrees_with_its_plan():
    import dataclasses
    import math

    from crt_core.models import build_model
    from crt_core.training.labelled_batches import plan_label
    from crt_core.training.tiny import tiny_job
    from crt_core.training.validation import generate_sentences, object_queries

    profile, data = tiny_job(images=4, objects=3)
    cfg = dataclasses.replace(profile.model, crt=CRTAddOns(spatial_plan=True), vocab_size=len(data.vocab))
    torch.manual_seed(0)
    model = build_model(cfg).eval()
    with torch.no_grad():                            # make the untrained decoder like "left": spatial beams exist
        model.generator.bias[data.vocab.stoi["left"]] += 4.0
    queries = object_queries(data.test)
    decode = dataclasses.replace(profile.decode, beam_size=4, plan_widen_to=None)   # one search (widening: below)
    for plan in (0, 1):
        model.plan.threshold = 1e-6 if plan else 1 - 1e-6                 # the head says yes (no) to every target
        got = generate_sentences(model, data.store, data.vocab, queries, decode, torch.device("cpu"))
        batch = data.store.batch(queries)
        tokens, scores = beam_search(model, batch, beam_size=4, max_len=decode.max_len, return_scores=True,
                                     return_all=True)
        for q, rows, sc in zip(queries, tokens.tolist(), scores.tolist()):
            beams = [data.vocab.decode(r) for r, s in zip(rows, sc) if math.isfinite(s)]
            agree = [b for b in beams if plan_label(b) == plan]
            assert got[q.ref_key] == (agree[0] if agree else beams[0])
    assert any(plan_label(s) for s in got.values())                  # the plan asked for one and got it


def test_crt_generate_gives_a_plan_model_the_beam_that_agrees_with_its_plan():
    import dataclasses
    from types import SimpleNamespace

    from crt_core.experiments.generate import Decoding, decode_batch
    from crt_core.models import build_model
    from crt_core.training.labelled_batches import plan_label
    from crt_core.training.tiny import tiny_job
    from crt_core.training.validation import object_queries

    profile, data = tiny_job(images=4, objects=3)
    torch.manual_seed(0)
    model = build_model(dataclasses.replace(profile.model, crt=CRTAddOns(spatial_plan=True),
                                            vocab_size=len(data.vocab))).eval()
    with torch.no_grad():
        model.generator.bias[data.vocab.stoi["left"]] += 4.0
    model.plan.threshold = 1e-6                                                # the plan asks every target for one
    batch = data.store.batch(object_queries(data.test))
    gen = SimpleNamespace(model=model, vocab=data.vocab, device=torch.device("cpu"))
    plain = [data.vocab.decode(r) for r in beam_search(model, batch, beam_size=4, max_len=12, min_len=1).tolist()]
    got = [s[0] for s in decode_batch(gen, batch, Decoding(method="beam", beam_size=4, max_len=12))]
    assert sum(map(plan_label, got)) > sum(map(plan_label, plain))           # more of them honour the plan
    assert all(g == p for g, p in zip(got, plain) if plan_label(p))          # a beam that already did is kept


def test_the_wider_second_search_changes_only_the_outputs_that_disobeyed_the_plan():
    import dataclasses
    import math

    from crt_core.models import build_model
    from crt_core.training.labelled_batches import plan_label
    from crt_core.training.tiny import tiny_job
    from crt_core.decoding.plan import plan_consistent_beam_search
    from crt_core.training.validation import object_queries

    profile, data = tiny_job(images=8, objects=4)
    torch.manual_seed(0)
    model = build_model(dataclasses.replace(profile.model, crt=CRTAddOns(spatial_plan=True),
                                            vocab_size=len(data.vocab))).eval()
    with torch.no_grad():                            # "left" likely enough to be in some beams, not in all
        model.generator.bias[data.vocab.stoi["left"]] += 0.5
    model.plan.threshold = 1e-6                                                # the plan asks every target for one
    batch = data.store.batch(object_queries(data.train))
    decode = lambda widen: [data.vocab.decode(r) for r in plan_consistent_beam_search(   # noqa: E731
        model, batch, data.vocab, 2, 12, widen_to=widen, plan_label=plan_label).tolist()]
    narrow, wide = decode(None), decode(16)
    tokens, scores = beam_search(model, batch, beam_size=16, max_len=12, return_scores=True, return_all=True)
    changed = 0
    for n, w, rows, sc in zip(narrow, wide, tokens.tolist(), scores.tolist()):
        agree16 = [b for b in (data.vocab.decode(r) for r, s in zip(rows, sc) if math.isfinite(s)) if plan_label(b)]
        if plan_label(n) or not agree16:
            assert w == n                                     # obeyed already, or no wider beam obeys: kept
        else:
            assert w == agree16[0]                            # the best agreeing beam of the wider search
            changed += 1
    assert changed > 0 and sum(map(plan_label, wide)) > sum(map(plan_label, narrow))
    assert decode(2) == narrow                                # not wider than the first search: off
