"""Listener reranking: λ = 0 is exactly beam search, a listener that strongly prefers one candidate gets it, the
reranking and evaluation listeners have different seeds and never see the test split."""
import pytest
import torch

from crt_core.data.vocab import BOS_ID, EOS_ID, PAD_ID
from crt_core.decoding.search import beam_search
from crt_core.models.listener import ListenerConfig
from crt_core.experiments.listener_runs import load_or_train_listener
from crt_core.decoding.rerank import (Query, RerankConfig, make_candidates, rerank_decode, rerank_select,
                                      speaker_logprob, valid_candidates)
from crt_core.training.listener import (check_listeners_independent, images_sha, load_rerank_listener,
                                        train_rerank_listener)

pytestmark = pytest.mark.usefixtures("one_torch_thread")
TINY = dict(d_model=32, n_heads=2, d_ff=64, dropout=0.0, epochs=1, batch_size=32)


@pytest.fixture(scope="module")
def data(tmp_path_factory, smoke_dataset):
    from crt_core.config import get_profile
    from crt_core.training import prepare_run_data

    p = get_profile("smoke")
    p.data.data_root = str(smoke_dataset)
    p.features.cache_dir = str(tmp_path_factory.getbasetemp() / "crt-features")
    return prepare_run_data(p)


@pytest.fixture(scope="module")
def model(data):
    from crt_core.config import ModelConfig
    from crt_core.models import build_model

    torch.manual_seed(0)
    cfg = ModelConfig(feat_dim=data.store.feat_dim, d_model=32, n_heads=2, n_enc_layers=1, n_dec_layers=1,
                      d_ff=48, dropout=0.0, vocab_size=len(data.vocab))
    m = build_model(cfg).eval()
    with torch.no_grad():
        m.generator.weight.mul_(3.0)
        m.generator.bias[EOS_ID] += 6.0
    return m


def _queries(data, n=6):
    from crt_core.training.validation import queries_of

    samples, queries = queries_of(data.test)
    return data.store.batch(samples[:n]), queries[:n]


def test_lambda_zero_returns_exactly_the_beam_output(data, model, tmp_path):
    listener, _ = train_rerank_listener(data, ListenerConfig(seed=1, **TINY))
    batch, queries = _queries(data)
    beam = beam_search(model, batch, beam_size=4, max_len=12)
    out = rerank_decode(model, batch, queries, data.store, data.vocab, listener,
                        RerankConfig(rerank_lambda=0.0, rerank_candidates=4, max_len=12))
    assert [e["sentences"][0] for e in out] == [data.vocab.decode(r) for r in beam.tolist()]


def test_strongly_preferring_listener_picks_its_candidate():
    speaker = torch.tensor([[-1.0, -2.0, -3.0], [-0.5, -0.6, float("-inf")]])
    listener = torch.tensor([[-9.0, -9.0, 0.0], [-9.0, 0.0, 0.0]])
    valid = torch.isfinite(speaker)
    assert rerank_select(speaker, listener, valid, 0.0)[:, 0].tolist() == [0, 0]
    assert rerank_select(speaker, listener, valid, 10.0)[:, 0].tolist() == [2, 1]   # invalid index 2 never wins
    assert rerank_select(speaker, listener, valid, 10.0, top_n=3)[1].tolist() == [1, 0, -1]


def test_reranked_decode_follows_a_listener_that_prefers_one_sentence(data, model):
    """End to end: a fake listener that gives log p 0 to one candidate text and -50 to all others."""
    batch, queries = _queries(data, 3)
    cfg = RerankConfig(rerank_lambda=5.0, rerank_candidates=4, rerank_samples=3, max_len=12)
    cand = make_candidates(model, batch, cfg, torch.Generator().manual_seed(0))
    rows = [[data.vocab.decode(r) for r in row] for row in cand.tokens.tolist()]
    valid = valid_candidates(rows, cand.speaker)
    wanted = [row[int(valid[i].nonzero()[-1])] for i, row in enumerate(rows)]   # the last valid candidate

    targets = torch.tensor([q.target for q in queries for _ in rows[0]])     # the examples' order, one call

    class Fake(torch.nn.Module):
        def forward(self, tokens, obj_feats, obj_boxes, obj_mask, bin_feats, bin_boxes):
            per_query = len(rows[0])          # rows are query-major: the query's own wanted sentence only
            hit = torch.tensor([data.vocab.decode(t) == wanted[k // per_query] for k, t in enumerate(tokens.tolist())])
            target = torch.zeros(obj_mask.shape).masked_fill(~obj_mask, float("-inf"))
            rows_ = torch.arange(len(targets))
            target[rows_, targets] = torch.where(hit, 50.0, -50.0)        # sure of the target, or sure it is not
            return target, torch.zeros(tokens.shape[0], 4)

    out = rerank_decode(model, batch, queries, data.store, data.vocab, Fake(), cfg,
                        generator=torch.Generator().manual_seed(0), keep_candidates=True)
    assert [e["sentences"][0] for e in out] == wanted
    assert all(sum(c["chosen"] for c in e["candidates"]) == 1 for e in out)


def test_sample_speaker_scores_are_length_normalised_logprobs(data, model):
    batch, _ = _queries(data, 2)
    toks, scores = beam_search(model, batch, beam_size=3, max_len=12, return_scores=True, return_all=True,
                               length_penalty=0.7)
    again = speaker_logprob(model, batch, toks, length_penalty=0.7)
    finite = torch.isfinite(scores) & (toks == EOS_ID).any(-1)     # finished beams (unfinished: -inf here)
    assert finite.any() and not torch.isfinite(again[~(toks == EOS_ID).any(-1)]).any()
    torch.testing.assert_close(again[finite], scores[finite], rtol=1e-4, atol=1e-4)


def test_listeners_have_different_seeds_and_never_see_the_test_split(data, tmp_path):
    evaluation, report = load_or_train_listener(_profile_of(data), data, ListenerConfig(**TINY),
                                                out_dir=tmp_path / "eval")
    path = tmp_path / "rerank" / "listener.pt"
    listener, meta = train_rerank_listener(data, ListenerConfig(seed=1, **TINY), out_path=path)
    _, saved = load_rerank_listener(path, data.vocab)
    assert saved == meta and meta["seed"] != report["config"]["seed"]
    assert meta["splits_seen"] == ["train"] and report["trained_on"].startswith("train split")
    assert meta["train_images_sha"] == images_sha([s.image_file for s in data.train])
    test_images = {s.image_file for s in data.test}
    assert not test_images & {s.image_file for s in data.train}
    assert meta["train_images"] == len({s.image_file for s in data.train})
    check_listeners_independent(meta, report)
    with pytest.raises(ValueError, match="different seeds"):
        check_listeners_independent({**meta, "seed": report["config"]["seed"]}, report)
    with pytest.raises(ValueError, match="evaluation listener's default seed"):
        train_rerank_listener(data, ListenerConfig(seed=0, **TINY))
    assert not torch.equal(next(listener.parameters()), next(evaluation.parameters()))


def _profile_of(data):
    from crt_core.config import get_profile

    return get_profile("smoke")


def test_rerank_config_rejects_bad_settings():
    with pytest.raises(ValueError, match="at least one candidate"):
        RerankConfig(rerank_candidates=0, rerank_samples=0)
    with pytest.raises(ValueError, match="rerank_lambda"):
        RerankConfig(rerank_lambda=-1.0)
    assert Query("a.png", 0, "tl").dest == "tl"


def test_generate_and_augment_rerank(smoke_crt_run, smoke_dataset, data, tmp_path, capsys):
    """`crt generate --rerank` with λ = 0 prints the beam's sentence; with λ > 0 it records the candidates;
    `crt augment --rerank` writes the reranking config into every generated object."""
    import json

    from crt_core.cli import main
    from crt_core.data.loading import load_scenes

    path = tmp_path / "rerank_listener.pt"
    train_rerank_listener(data, ListenerConfig(seed=1, **TINY), out_path=path)
    scene = load_scenes(smoke_dataset, "validation")[0]
    b = scene.objects[0].bbox
    base = ["generate", "--checkpoint", str(smoke_crt_run / "best.pt"),
            "--image", str(smoke_dataset / "image_file" / scene.image_file),
            "--target", f"{b.x},{b.y},{b.width},{b.height}", "--dest", "br", "--json", "--max-len", "12"]
    assert main(base + ["--beam", "3"]) == 0
    beam = json.loads(capsys.readouterr().out)["sentences"]
    assert main(base + ["--rerank", str(path), "--rerank-lambda", "0", "--rerank-k", "3"]) == 0
    assert json.loads(capsys.readouterr().out)["sentences"] == beam
    assert main(base + ["--rerank", str(path), "--rerank-k", "3", "--rerank-samples", "2"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert len(out["rerank"]["candidates"]) == 5 and out["decoding"]["rerank"]["rerank_samples"] == 2
    assert out["rerank"]["listener_meta"]["splits_seen"] == ["train"]
    assert main(base + ["--rerank", str(tmp_path / "missing.pt")]) == 2
    capsys.readouterr()
    aug = tmp_path / "aug"
    assert main(["augment", "--checkpoint", str(smoke_crt_run / "best.pt"), "--data", str(smoke_dataset),
                 "--out", str(aug), "--max-images", "1", "--beam", "2", "--rerank", str(path), "--quiet",
                 "--max-len", "12"]) == 0
    line = json.loads((aug / "en.train.jsonl").read_text().splitlines()[0])
    assert all(o["generated"]["decoding"]["rerank"]["rerank_listener"] == str(path) for o in line["objects"])


def test_rerank_run_scores_writes_reads_back_and_fills_the_tables(smoke_crt_run, data, tmp_path):
    """One reranked run: K and λ from the valid grid, both listeners named, the test split scored like a run,
    read back unchanged on a second call, a '+ listener reranking' row in Tables II/III and a claims row."""
    import json
    import shutil
    import types

    from crt_core.report.tables.claims import VERDICTS, rerank_rows as claim_rerank_rows
    from crt_core.evaluation.metrics import Scorer
    from crt_core.report.tables.tables_methods import rerank_note, rerank_rows
    from crt_core.experiments.rerank_runs import (KS, LAMBDAS, load_rerank_results, pooled_identification_hits,
                                                  rerank_run, rerank_summary)

    run = tmp_path / "runs" / "smoke_crt_g_s0"
    run.mkdir(parents=True)
    shutil.copy(smoke_crt_run / "best.pt", run / "best.pt")
    (run / "run.json").write_text(json.dumps({"profile": "smoke", "method": "crt", "condition": "g", "seed": 0}))
    evaluation = load_or_train_listener(_profile_of(data), data, ListenerConfig(**TINY), out_dir=tmp_path / "eval")
    path = tmp_path / "rerank.pt"
    listener, meta = train_rerank_listener(data, ListenerConfig(seed=1, **TINY), out_path=path)
    real = Scorer()
    scorer = types.SimpleNamespace(score=lambda c, r: real.score(c, r, metrics=("BLEU4", "CIDEr-D")))
    try:
        with pytest.raises(ValueError, match="different seeds"):
            rerank_run(run, data, (listener, {**meta, "seed": 0}, path), evaluation, scorer, ks=(2,),
                       lambdas=(0.0, 1.0))
        out = rerank_run(run, data, (listener, meta, path), evaluation, scorer, ks=(2, 3), lambdas=(0.0, 1.0))
    finally:
        real.close()
    assert out["rerank"]["rerank_candidates"] in (2, 3, 4) and out["rerank"]["rerank_lambda"] in (0.0, 1.0)
    assert len(out["valid_grid"]) == 1 + 2 * 2 and out["samples"] == sum(len(s.objects) for s in data.test)
    assert out["listeners"]["reranking"]["seed"] == 1 and out["listeners"]["evaluation"]["seed"] == 0
    assert out["listeners"]["reranking"]["splits_seen"] == ["train"]
    assert out["sentences_per_s"] > 0 and out["plain_sentences_per_s"] > 0 and "CIDEr-D" in out
    lines = (run / "rerank" / "predictions.jsonl").read_text().splitlines()
    assert len(lines) == out["samples"] and {"prediction", "plain"} <= set(json.loads(lines[0]))
    stamp = (run / "rerank" / "metrics.json").stat().st_mtime_ns
    again = rerank_run(run, data, (listener, meta, path), evaluation, scorer=None, ks=(2, 3),
                       lambdas=(0.0, 1.0))                                  # read back: no scoring
    assert again == json.loads((run / "rerank" / "metrics.json").read_text())
    assert (run / "rerank" / "metrics.json").stat().st_mtime_ns == stamp
    df = load_rerank_results(tmp_path / "runs", "smoke")
    assert list(df["run_id"]) == ["smoke_crt_g_s0"] and df["K"].iloc[0] == out["rerank"]["rerank_candidates"]
    assert set(rerank_summary(df).columns) >= {"unique_id_share", "plain_unique_id", "slowdown"}
    rows = rerank_rows(df, lambda name: [name], [], "SPICE off")
    assert len(rows) == 1 and rows[0][0] == "CRT + listener reranking"
    assert "sentences/s" in rerank_note(df)[0]
    reranked, plain, seeds = pooled_identification_hits(tmp_path / "runs", "smoke")
    claim = claim_rerank_rows(tmp_path / "runs", "smoke", n_boot=200)[0]
    if out["unique_identification_gain"].get("hits"):
        assert seeds == 1 and set(reranked) == set(plain) and claim.verdict in VERDICTS
    else:
        assert claim.verdict == "no data"
    assert set(KS) == {3, 5, 8} and 0.0 in LAMBDAS


def test_load_rerank_results_names_the_file_and_field_of_bad_input(tmp_path):
    import json

    from crt_core.experiments.rerank_runs import load_rerank_results

    folder = tmp_path / "smoke_crt_g_s0" / "rerank"
    folder.mkdir(parents=True)
    (folder / "metrics.json").write_text(json.dumps({"BLEU4": 1.0}))
    with pytest.raises(FileNotFoundError, match="run.json: missing beside"):
        load_rerank_results(tmp_path, "smoke")
    (tmp_path / "smoke_crt_g_s0" / "run.json").write_text(json.dumps({"profile": "smoke", "method": "crt",
                                                                       "condition": "g", "seed": 0}))
    with pytest.raises(ValueError, match=r"metrics\.json: field 'rerank' is missing"):
        load_rerank_results(tmp_path, "smoke")


def test_a_plan_model_reranks_only_the_candidates_that_agree_with_its_plan(data, monkeypatch):
    """A spatial-plan model: a listener that prefers the sentence without a spatial expression gets it only where
    the plan says none is needed; where the plan asks for one the agreeing candidate wins; a model without a plan
    (and a row where nothing agrees) leaves every candidate in play."""
    import crt_core.decoding.rerank as rerank
    from crt_core.decoding.rerank import Candidates, plan_agreement, restrict_to_plan
    from crt_core.evaluation.identification import plan_label

    refs = [t for s in data.train for o in s.objects for t in o.instructions]
    texts = [next(t for t in refs if plan_label(t) == 1), next(t for t in refs if plan_label(t) == 0)]
    ids = [[i for i in data.vocab.encode(t)[0] if i != BOS_ID] for t in texts]
    length = max(map(len, ids))
    tokens = torch.tensor([[row + [PAD_ID] * (length - len(row)) for row in ids]] * 2)      # (B=2, C=2, T)
    decoded = [data.vocab.decode(row) for row in ids]
    assert [plan_label(t) for t in decoded] == [1, 0]                  # spatial first, the listener's pick second

    monkeypatch.setattr(rerank, "make_candidates", lambda *a, **k: Candidates(tokens, torch.tensor(
        [[-1.0, -2.0], [-1.0, -2.0]]), ["beam", "beam"]))
    monkeypatch.setattr(rerank, "listener_logprob", lambda *a, **k: (torch.tensor([[-30.0, 0.0], [-30.0, 0.0]]),
                                                                     torch.ones(2, 2, dtype=torch.bool)))

    class PlanModel:
        def __init__(self, plans):
            self.plan, self.plans = object(), plans

        def encode(self, batch):
            return {"plan": torch.tensor(self.plans)}

    class NoPlan:
        plan = None

    batch, queries = _queries(data, 2)
    cfg = RerankConfig(rerank_lambda=8.0, rerank_candidates=2, max_len=12)
    pick = (lambda m: [e["sentences"][0] for e in rerank_decode(m, batch, queries, data.store, data.vocab, None, cfg,
                                                                 plan_label=plan_label)])
    assert pick(PlanModel([1, 0])) == [decoded[0], decoded[1]]
    assert pick(NoPlan()) == [decoded[1], decoded[1]]
    with pytest.raises(ValueError, match="plan_label"):                 # never a silent plan-blind choice
        rerank_decode(PlanModel([1, 0]), batch, queries, data.store, data.vocab, None, cfg)

    agree = plan_agreement(PlanModel([1, 0]), batch, [decoded, decoded], plan_label)
    assert agree.tolist() == [[True, False], [False, True]]
    assert plan_agreement(NoPlan(), batch, [decoded], None) is None
    valid = torch.tensor([[False, True], [True, True]])
    assert restrict_to_plan(valid, agree).tolist() == [[False, True], [False, True]]   # row 0: none valid agrees
    with pytest.raises(ValueError, match="agreement"):
        restrict_to_plan(valid, agree[:1])


def test_the_plain_side_of_a_plan_models_comparison_is_its_own_plan_consistent_decoding(data):
    """compare_on_test on a spatial-plan model: "plain beam" is what the run's test evaluation writes (the
    plan-consistent beam search, widened as decode.plan_widen_to), and its reranked side only offers candidates
    that agree with the plan where some do."""
    from crt_core.config import CRTAddOns, ModelConfig
    from crt_core.experiments.rerank_study import compare_on_test
    from crt_core.models import build_model
    from crt_core.decoding.plan import plan_consistent_beam_search
    from crt_core.evaluation.identification import plan_label
    from crt_core.training.validation import queries_of

    torch.manual_seed(0)
    cfg = ModelConfig(feat_dim=data.store.feat_dim, d_model=32, n_heads=2, n_enc_layers=1, n_dec_layers=1, d_ff=48,
                      dropout=0.0, vocab_size=len(data.vocab), crt=CRTAddOns(spatial_plan=True))
    planner = build_model(cfg).eval()
    listener, _ = train_rerank_listener(data, ListenerConfig(seed=1, **TINY))
    rerank_cfg = RerankConfig(rerank_lambda=1.0, rerank_candidates=3, rerank_samples=2, max_len=10)
    out = compare_on_test(planner, data, listener, listener, rerank_cfg, plain_beam=3, max_len=10, plan_widen_to=5)
    samples, _ = queries_of(data.test)
    toks = plan_consistent_beam_search(planner, data.store.batch(samples), data.vocab, 3, 10, 0.0, widen_to=5,
                                       plan_label=plan_label)
    want = {s.ref_key: data.vocab.decode(r) for s, r in zip(samples, toks.tolist())}
    assert out["predictions"]["plain beam"] == want
    assert set(out["predictions"]["reranked"]) == set(want)


def test_shared_candidate_tables_equal_the_tables_built_one_by_one(data, model):
    """rerank_study.candidate_tables decodes each query once (one beam search per width, one set of samples
    shared by every K) and gives exactly what candidate_table gives per K, the plain-beam table included."""
    import dataclasses

    from crt_core.experiments.rerank_study import candidate_table, candidate_tables

    listener, _ = train_rerank_listener(data, ListenerConfig(seed=1, **TINY))
    base = RerankConfig(rerank_samples=3, max_len=12, seed=0)
    plain, tables = candidate_tables(model, data, data.valid, listener, base, ks=(2, 3), plain_beam=2, batch_size=5)
    want_plain = candidate_table(model, data, data.valid, listener,
                                 dataclasses.replace(base, rerank_candidates=2, rerank_samples=0), batch_size=5)
    wants = {k: candidate_table(model, data, data.valid, listener, dataclasses.replace(base, rerank_candidates=k),
                                batch_size=5) for k in (2, 3)}
    for got, want in [(plain, want_plain), *((tables[k], wants[k]) for k in (2, 3))]:
        assert got["keys"] == want["keys"] and got["sentences"] == want["sentences"]
        for name in ("speaker", "listener", "listener_ok", "valid"):
            assert torch.equal(got[name], want[name]), name
    assert tables[3]["speaker"].shape[1] == 3 + 3 and plain["speaker"].shape[1] == 2
