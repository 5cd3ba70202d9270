"""Relations (model.crt.relations, ours): the own-detection flag, the similarity inputs, the pairwise same-kind
objective and its labels from the objects' own instructions, on hand-made scenes."""
import itertools

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from crt_core.config import CRTAddOns, ModelConfig
from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_PAD, ROLE_TARGET, FeatureBatch
from crt_core.models.crt import CRTModel
from crt_core.models.relations import (UNLABELLED, SameKindEmbedding, box_iou_matrix, own_detection_flags,
                                       same_kind_loss, target_similarity)
from crt_core.training.same_kind import kind_table, object_kind, rank_auc, region_kinds

FEAT = 16
ROLES = torch.tensor([[ROLE_TARGET, ROLE_DESTINATION, ROLE_CONTEXT, ROLE_CONTEXT, ROLE_CONTEXT, ROLE_PAD]])
BOXES = torch.tensor([[[0.40, 0.40, 0.50, 0.50],      # target
                       [0.70, 0.70, 0.90, 0.90],      # destination bin
                       [0.41, 0.40, 0.51, 0.50],      # the target's own detection (IoU 0.82)
                       [0.10, 0.10, 0.20, 0.20],      # another object
                       [0.60, 0.10, 0.70, 0.20],      # a third
                       [0.0, 0.0, 0.0, 0.0]]])        # padding


def tiny(streams: tuple[str, ...] = ModelConfig.streams, **crt) -> ModelConfig:
    """A small CRT with the add-on fields ``crt`` (``relations="cosine"``)."""
    return ModelConfig(feat_dim=FEAT, d_model=32, n_heads=2, n_enc_layers=1, n_dec_layers=1, d_ff=64, dropout=0.0,
                       vocab_size=20, streams=streams, crt=CRTAddOns(relation_dim=8, **crt))


def test_box_iou_matrix_on_hand_made_boxes():
    a = torch.tensor([[0.0, 0.0, 0.5, 0.5], [0.0, 0.0, 0.0, 0.0]])
    b = torch.tensor([[0.0, 0.0, 0.5, 0.5], [0.25, 0.0, 0.75, 0.5], [0.6, 0.6, 0.9, 0.9]])
    iou = box_iou_matrix(a, b)
    assert iou.shape == (2, 3)
    assert iou[0].tolist() == pytest.approx([1.0, 1 / 3, 0.0])
    assert iou[1].tolist() == [0.0, 0.0, 0.0]          # an empty box overlaps nothing, no NaN


def test_only_the_context_copy_of_the_target_is_flagged_as_its_own_detection():
    assert own_detection_flags(BOXES, ROLES).tolist() == [[False, False, True, False, False, False]]
    no_target = ROLES.masked_fill(ROLES == ROLE_TARGET, ROLE_PAD)
    assert not own_detection_flags(BOXES, no_target).any()


def test_cosine_similarity_marks_the_look_alike_and_the_embedding_is_symmetric():
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(1, 6, FEAT, generator=g)
    feats[0, 4] = 2.0 * feats[0, 0]                    # a look-alike: the target's feature, brighter
    s = target_similarity(feats, ROLES, "cosine", None)
    assert s[0, 4] == pytest.approx(1.0, abs=1e-6) and s[0, 3] < 0.9
    emb = SameKindEmbedding(FEAT, 8)
    e = emb.embed(feats[0])
    assert torch.allclose(emb.pair_logits(e, e), emb.pair_logits(e, e).T, atol=1e-6)
    with pytest.raises(ValueError, match="relations"):
        target_similarity(feats, ROLES, "bogus", None)


def test_the_target_slot_reads_whether_a_look_alike_other_than_its_own_detection_is_there():
    """The relation input changes the target slot's encoding when a context region turns into a look-alike, and
    not when only the target's own detection changes its similarity (it is excluded from the max). The CRB's h_V
    has no attention: the target slot's row changes through the relation term alone."""
    torch.manual_seed(0)
    model = CRTModel(tiny(relations="cosine")).eval()
    g = torch.Generator().manual_seed(1)
    feats = torch.randn(1, 6, FEAT, generator=g)
    look = feats.clone()
    look[0, 4] = feats[0, 0]
    own_changed = feats.clone()
    own_changed[0, 2] = -feats[0, 0]
    with torch.no_grad():
        h = [model.crb(f, ROLES, BOXES)[0][0, 0] for f in (feats, look, own_changed)]
    assert not torch.allclose(h[0], h[1], atol=1e-4)
    assert torch.allclose(h[0], h[2], atol=1e-6)
    plain = CRTModel(tiny(streams=("target",)))
    assert getattr(plain.crb, "relation") is None


def test_a_stream_the_model_does_not_see_reaches_no_relation_input():
    """Under an ablation without the context stream ((f): destination and target), the relation terms, the plan's
    look-alike score and the pairwise objective read no context region (CaseRelationBlock.seen_roles): a context
    region turned into a look-alike changes nothing, and the only labelled region seen, the target, makes no pair.
    Under (g) the same change reaches the plan's score, and the context's labels make pairs."""
    g = torch.Generator().manual_seed(1)
    feats = torch.randn(1, 6, FEAT, generator=g)
    look = feats.clone()
    look[0, 4] = feats[0, 0]                                   # the third context region: the target's twin
    kinds = torch.tensor([[0, UNLABELLED, 0, 1, 0, UNLABELLED]])

    def states(streams):
        torch.manual_seed(0)
        model = CRTModel(tiny(relations="learned", spatial_plan=True, plan_inputs="score", streams=streams)).eval()
        with torch.no_grad():
            return [model.encode(FeatureBatch(f, BOXES, ROLES, region_kinds=kinds)) for f in (feats, look)]

    plain, twin = states(("destination", "target"))
    assert torch.equal(plain["memory"], twin["memory"]) and torch.equal(plain["plan_logit"], twin["plan_logit"])
    assert float(plain["same_kind_loss"]) == 0.0
    plain, twin = states(ModelConfig.streams)
    assert not torch.allclose(plain["plan_logit"], twin["plan_logit"])
    assert float(plain["same_kind_loss"]) > 0.0


def test_the_pairwise_objective_is_balanced_skips_unlabelled_regions_and_reaches_held_out_pairs():
    """Hand-made kinds: 6 clusters in feature space; training the embedding on some pairs lifts the AUC on unseen
    members of the same clusters close to 1 (the pairwise-objective test)."""
    torch.manual_seed(0)
    centres = torch.randn(6, FEAT) * 2
    def draw(n):
        k = torch.randint(6, (n,))
        return centres[k] + 0.7 * torch.randn(n, FEAT), k
    emb = SameKindEmbedding(FEAT, 8)
    x_test, k_test = draw(60)
    def auc():
        with torch.no_grad():
            e = emb.embed(x_test)
            s = emb.pair_logits(e, e)
        off = ~torch.eye(60, dtype=torch.bool)
        return rank_auc((k_test[:, None] == k_test[None, :])[off].numpy(), s[off].numpy())
    before = auc()
    opt = torch.optim.Adam(emb.parameters(), lr=1e-2)
    for _ in range(150):
        x, k = draw(48)
        k[::7] = UNLABELLED
        loss, pairs = same_kind_loss(emb, x.view(4, 12, FEAT), k.view(4, 12))
        opt.zero_grad()
        loss.backward()
        opt.step()
    labelled = int((k >= 0).sum())
    assert pairs == labelled * (labelled - 1)
    assert auc() > max(0.95, before)
    # no labelled pair: loss 0 and no pairs, never NaN
    zero, n = same_kind_loss(emb, x.view(4, 12, FEAT), torch.full((4, 12), UNLABELLED))
    assert n == 0 and float(zero) == 0.0


def test_the_learned_relation_trains_only_through_the_pairwise_objective():
    torch.manual_seed(0)
    model = CRTModel(tiny(relations="learned")).train()
    feats = torch.randn(1, 6, FEAT)
    kinds = torch.tensor([[0, UNLABELLED, 0, 1, 2, UNLABELLED]])
    tokens = torch.randint(4, 20, (1, 5))
    out = model(FeatureBatch(feats, BOXES, ROLES), tokens)
    assert float(out.aux_loss) == 0.0                  # no labels: no pairwise term
    F.cross_entropy(out.logits.flatten(0, 1), tokens.flatten()).backward()
    assert model.crb.relation.embedding.mlp[0].weight.grad is None     # the input is detached
    out = model(FeatureBatch(feats, BOXES, ROLES, region_kinds=kinds), tokens)
    assert float(out.aux_loss.detach()) > 0
    out.aux_loss.backward()
    assert model.crb.relation.embedding.mlp[0].weight.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="same_kind_weight"):
        CRTModel(tiny(relations="learned", same_kind_weight=0.0))
    with pytest.raises(ValueError, match="target stream"):
        CRTModel(tiny(relations="cosine", streams=("context",)))


def _scene() -> Scene:
    objs = [SceneObject(BBox(40, 40, 10, 10), "A", ["Move the red can to the top left box.",
                                                  "Put the left red can in the upper left box.",
                                                  "Take the blue cup."]),
            SceneObject(BBox(10, 10, 10, 10), "B", ["Grab the red can and put it in the bottom box."]),
            SceneObject(BBox(60, 10, 10, 10), "C", ["Move the blue and white cup to the right box."]),
            SceneObject(BBox(80, 80, 10, 10), "D", ["Move it over there."])]
    return Scene("img.jpg", objs)


def test_kinds_come_from_the_instructions_majority_and_map_onto_detections():
    scene = _scene()
    assert object_kind(scene.objects[0])[1] == ("red",)
    assert object_kind(scene.objects[2])[1] == ("blue", "white")
    assert object_kind(scene.objects[3]) is None
    table, names = kind_table([scene])
    ids = table["img.jpg"]
    assert ids[0] == ids[1] != ids[2] and ids[3] == UNLABELLED and len(names) == 2
    obj_boxes = torch.tensor([[0.40, 0.40, 0.50, 0.50], [0.10, 0.10, 0.20, 0.20], [0.60, 0.10, 0.70, 0.20],
                              [0.80, 0.80, 0.90, 0.90]])
    got = region_kinds(BOXES[0], ROLES[0], obj_boxes, ids)
    assert got.tolist() == [ids[0], UNLABELLED, ids[0], ids[1], ids[2], UNLABELLED]


def test_the_rank_auc_matches_counting_pairs():
    rng = np.random.default_rng(0)
    y = rng.random(40) < 0.3
    s = np.round(rng.random(40), 1)                    # ties on purpose
    pos, neg = s[y], s[~y]
    brute = np.mean([(p > n) + 0.5 * (p == n) for p, n in itertools.product(pos, neg)])
    assert rank_auc(y, s) == pytest.approx(brute)
    assert np.isnan(rank_auc(np.zeros(5, dtype=bool), s[:5]))
