"""The source-bin option (model.crt.source_bin, ours): the bin holding the target, found from the boxes, reaches the
target slot through the destination's projection; a batch without it is refused."""
import pytest
import torch

from crt_core.config import CRTAddOns, ModelConfig
from crt_core.features.regions import source_bin_index
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_TARGET, FeatureBatch
from crt_core.models.crt import CRTModel

BINS = torch.tensor([[0.0, 0.0, 0.5, 0.5], [0.5, 0.0, 1.0, 0.5], [0.0, 0.5, 0.5, 1.0], [0.5, 0.5, 1.0, 1.0]])


@pytest.mark.parametrize("box, index", [([0.1, 0.1, 0.2, 0.2], 0), ([0.7, 0.1, 0.8, 0.3], 1),
                                        ([0.1, 0.7, 0.3, 0.9], 2), ([0.6, 0.6, 0.9, 0.9], 3),
                                        ([0.45, 0.1, 0.52, 0.2], 0)])       # centre 0.485: still the left bin
def test_the_source_bin_is_the_bin_holding_the_targets_centre(box, index):
    assert source_bin_index(torch.tensor(box), BINS) == index


def test_outside_every_bin_the_nearest_bin_centre_wins():
    bins = torch.tensor([[0.0, 0.0, 0.4, 0.4], [0.6, 0.0, 1.0, 0.4], [0.0, 0.6, 0.4, 1.0], [0.6, 0.6, 1.0, 1.0]])
    assert source_bin_index(torch.tensor([0.42, 0.45, 0.46, 0.49]), bins) == 0


def _batch(source_feat):
    g = torch.Generator().manual_seed(0)
    feats = torch.randn(1, 4, 8, generator=g)
    boxes = torch.tensor([[[0.1, 0.1, 0.2, 0.2], [0.5, 0.5, 1.0, 1.0], [0.6, 0.1, 0.7, 0.2], [0.1, 0.6, 0.2, 0.7]]])
    roles = torch.tensor([[ROLE_TARGET, ROLE_DESTINATION, ROLE_CONTEXT, ROLE_CONTEXT]])
    return FeatureBatch(feats, boxes, roles, source_bin_feat=source_feat, source_bin_box=BINS[:1])


def test_the_target_slot_sees_its_bin_and_nothing_else_does():
    torch.manual_seed(0)
    cfg = ModelConfig(feat_dim=8, d_model=16, n_heads=2, n_enc_layers=1, n_dec_layers=1, d_ff=32, dropout=0.0,
                      vocab_size=20, max_regions=4, crt=CRTAddOns(source_bin=True, position_in_crb=True))
    model = CRTModel(cfg).eval()
    a, b = torch.randn(1, 8), torch.randn(1, 8)
    with torch.no_grad():
        ha, _ = model.crb(*_args(_batch(a)))
        hb, _ = model.crb(*_args(_batch(b)))
    assert not torch.allclose(ha[0, 0], hb[0, 0], atol=1e-5)           # the target slot changes with its bin
    assert torch.allclose(ha[0, 1:], hb[0, 1:])                        # the other slots do not
    model.train()
    out = model(_batch(a), torch.randint(4, 20, (1, 5)))
    out.logits.sum().backward()
    assert model.crb.source_tag.grad.abs().sum() > 0
    with pytest.raises(ValueError, match="source_bin_feat"):
        model.encode(FeatureBatch(*_args(_batch(a))[:1], _batch(a).region_boxes, _batch(a).region_roles))
    with pytest.raises(ValueError, match="destination streams"):
        CRTModel(ModelConfig(feat_dim=8, d_model=16, n_heads=2, vocab_size=20, crt=CRTAddOns(source_bin=True),
                             streams=("target", "context")))


def _args(batch):
    return batch.region_feats, batch.region_roles, batch.region_boxes, (batch.source_bin_feat, batch.source_bin_box)
