"""The notebooks' primers: the anatomy adds up, BLEU-4 by hand equals pycocoevalcap's, CIDEr-D's weights favour
rare n-grams, and the decoding comparison decodes one sample three ways."""
import pytest
import torch

from crt_core.config import ModelConfig
from crt_core.data.vocab import Vocabulary, tokenize
from crt_core.models import build_model
from crt_core.models.base import ROLE_CONTEXT, ROLE_DESTINATION, ROLE_TARGET, FeatureBatch
from crt_core.report.teaching.primers import (bleu_by_hand, cider_weights, decoding_comparison, model_anatomy,
                                              repeated_ngrams)

REFS = ["put the red can in the top left box", "move the red tin to the upper left bin",
        "grab the red can next to the bottle and put it in the upper left box"]


@pytest.mark.parametrize("method", ["crt", "ort", "sat"])
def test_anatomy_adds_up_and_names_the_equations(method):
    model = build_model(ModelConfig(feat_dim=12, d_model=32, n_heads=4, n_enc_layers=2, n_dec_layers=1, d_ff=48,
                                    vocab_size=30, method=method))
    table = model_anatomy(model)
    assert table["parameters"].sum() == model.num_parameters()
    if method != "sat":
        eqs = set(table["paper eq."])
        assert {"(3)", "(4)", "(8)", "(9)", "(11)", "(12)", "unnumbered, CRB"} <= eqs
        assert table.loc[table["paper eq."] == "(3)", "layers"].item() == 2


@pytest.mark.parametrize("cand", ["move the red can to the upper left box", "the red can", "put it in the box box"])
def test_bleu_by_hand_equals_pycocoevalcap(cand):
    pytest.importorskip("pycocoevalcap")
    from crt_core.evaluation.metrics import bleu4

    mine = bleu_by_hand(cand, REFS)
    _, per = bleu4({"a": " ".join(tokenize(cand))}, {"a": [" ".join(tokenize(r)) for r in REFS]})
    assert mine["BLEU4"] == pytest.approx(per[0], rel=1e-6, abs=1e-9)
    assert mine["rows"][0]["clipped matches"] <= mine["rows"][0]["candidate n-grams"]


def test_bleu_clips_repeated_words():
    rows = bleu_by_hand("box box box box", ["the box"])["rows"]
    assert rows[0]["clipped matches"] == 1 and rows[0]["candidate n-grams"] == 4


def test_cider_weights_favour_rare_ngrams():
    refs = {"a": REFS, "b": ["move the blue box to the lower right box"], "c": ["take the green cup to the left box"]}
    w = cider_weights("move the red can to the upper left box", REFS, refs, top=50).set_index("n-gram")
    assert w.loc["the", "idf"] == 0.0 and w.loc["red", "idf"] > w.loc["move", "idf"] >= 0
    assert w.loc["red can", "in this item's references"]


def test_repeated_ngrams_finds_the_greedy_loop():
    assert repeated_ngrams("the yellow and yellow and yellow box") == ["yellow and", "and yellow"]
    assert repeated_ngrams("move the red can") == []


def test_decoding_comparison_one_sample():
    torch.manual_seed(0)
    vocab = Vocabulary.build(["move the red can to the left box", "put the blue cup in the right bin"], min_freq=1)
    model = build_model(ModelConfig(feat_dim=12, d_model=32, n_heads=4, n_enc_layers=1, n_dec_layers=1, d_ff=48,
                                    vocab_size=len(vocab)))
    boxes = torch.tensor([[[0.1, 0.1, 0.2, 0.2], [0.5, 0.0, 1.0, 0.5], [0.3, 0.3, 0.4, 0.5]]])
    batch = FeatureBatch(torch.randn(1, 3, 12), boxes, torch.tensor([[ROLE_TARGET, ROLE_DESTINATION, ROLE_CONTEXT]]))
    table = decoding_comparison(model, batch, vocab, max_len=8, num=2)
    assert list(table["decoding"]) == ["greedy", "beam 3", "nucleus p=0.9 #1", "nucleus p=0.9 #2"]
    assert table["sentence"].map(lambda s: isinstance(s, str)).all() and (table["words"] >= 0).all()
    with pytest.raises(ValueError):
        decoding_comparison(model, FeatureBatch(boxes.new_zeros(2, 3, 12), boxes.repeat(2, 1, 1),
                                                torch.tensor([[1, 2, 3]]).repeat(2, 1)), vocab, max_len=8)
