"""The SCST reward's CIDEr-D against pycocoevalcap's on the same references (parity), and with fixed df."""
import pytest

from crt_core.data.vocab import tokenize
from crt_core.evaluation.cider_reward import CiderReward
from crt_core.evaluation.metrics import cider_d

REFS = {
    "a": ["move the red can to the top left box", "put the red can in the upper left bin"],
    "b": ["move the blue cup to the bottom right box", "place the blue cup into the lower right box",
          "put the cup in the bottom right box"],
    "c": ["move the green bottle next to the red can to the top right box"],
    "d": ["pick up the yellow sandal and put it in the bottom left box", "move the yellow sandal to the lower left"],
}
CANDIDATES = {"a": "move the red can to the upper left box", "b": "move the blue cup to the box",
              "c": "move the green bottle to the top right box", "d": "move the the the"}


def test_it_equals_pycocoevalcaps_cider_d_when_the_df_come_from_the_same_references():
    cand = {k: " ".join(tokenize(v)) for k, v in CANDIDATES.items()}
    refs = {k: [" ".join(tokenize(r)) for r in v] for k, v in REFS.items()}
    mean, per = cider_d(cand, refs)
    reward = CiderReward({k: [tokenize(r) for r in v] for k, v in REFS.items()})
    ours = [reward.score(tokenize(CANDIDATES[k]), [tokenize(r) for r in REFS[k]]) for k in sorted(cand)]
    assert ours == pytest.approx(per, rel=1e-9, abs=1e-12)
    assert sum(ours) / len(ours) == pytest.approx(mean)


def test_fixed_df_make_a_sentences_score_independent_of_its_batch():
    reward = CiderReward({k: [tokenize(r) for r in v] for k, v in REFS.items()})
    alone = reward.score(tokenize(CANDIDATES["a"]), [tokenize(r) for r in REFS["a"]])
    batch = reward.scores([tokenize(CANDIDATES[k]) for k in "ab"], [[tokenize(r) for r in REFS[k]] for k in "ab"])
    assert batch[0] == alone and alone > batch[1] > 0
    perfect = reward.score(tokenize(REFS["c"][0]), [tokenize(REFS["c"][0])])
    assert perfect == pytest.approx(10.0)                          # a sentence equal to its one reference
    with pytest.raises(ValueError, match="empty"):
        CiderReward({})
