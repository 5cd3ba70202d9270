# Frozen record: kept to show how the results beside it were made (last changed at commit 380754d). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: reranking with the speaker as its own listener (crt_core.decoding.pragmatic).

For RUN: candidates per object = 3 beams + 10 samples (temperature 1, top_p 1, seed 0), scored by
log p_S(y | t)/lp + λ · log L_S(t | y) with L_S the speaker normalised over the scene's annotated objects.
λ is chosen on the valid split as the largest of the grid whose valid CIDEr-D (fast, Python) stays within
TOLERANCE points of λ = 0; the identification checker is only read on the outputs, never for the choice.
Writes pragmatic_<name>.json beside this script. Run from the repository root:
    .venv/bin/python results/experiments/lookalikes/pragmatic.py RUN [name]
"""
import json
import sys
import time
from pathlib import Path

import torch

from crt_core.decoding.pragmatic import pragmatic_scores, speaker_listener_logprob
from crt_core.decoding.rerank import RerankConfig, make_candidates, valid_candidates
from crt_core.evaluation.metrics import Scorer, fast_cider_d
from crt_core.experiments.grid import output_scores
from crt_core.data.records import ref_key
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data
from crt_core.training.validation import queries_of

HERE = Path(__file__).parent
LAMBDAS = (0.0, 0.5, 1.0, 2.0, 4.0, 8.0)
TOLERANCE = 3.0
run = Path(sys.argv[1])
name = sys.argv[2] if len(sys.argv) > 2 else run.name
model, profile, _ = load_run_model(run / "best.pt")
model.eval()
data = prepare_run_data(profile, progress=False)
cfg = RerankConfig(rerank_candidates=3, rerank_samples=10, top_p=1.0, seed=0)


def choices(scenes):
    """{λ: {ref_key: sentence}} and the speaker-listener's pick share of the chosen sentences."""
    samples, queries = queries_of(scenes)
    gen = torch.Generator().manual_seed(cfg.seed)
    out = {lam: {} for lam in LAMBDAS}
    picked = {lam: [] for lam in LAMBDAS}
    for start in range(0, len(samples), 32):
        chunk, qs = samples[start:start + 32], queries[start:start + 32]
        cand = make_candidates(model, data.store.batch(chunk), cfg, gen)
        sentences = [[data.vocab.decode(r) for r in rows] for rows in cand.tokens.tolist()]
        valid = valid_candidates(sentences, cand.speaker)
        listener, picks = speaker_listener_logprob(model, data.store, qs, cand.tokens)
        for lam in LAMBDAS:
            # the candidates' speaker scores already carry lp(|y|) (α = 0 here): lengths of 1 leave them as they are
            score = pragmatic_scores(cand.speaker, torch.ones_like(cand.speaker), listener, lam)
            best = score.masked_fill(~valid, float("-inf")).argmax(dim=1)
            for s, row, j, pk in zip(chunk, sentences, best.tolist(), picks.tolist()):
                out[lam][s.ref_key] = row[j]
                picked[lam].append(bool(pk[j]))
    return out, {lam: 100.0 * sum(v) / len(v) for lam, v in picked.items()}


def refs(scenes):
    return {ref_key(s.image_file, i): o.instructions for s in scenes for i, o in enumerate(s.objects)}


t0 = time.perf_counter()
cached = Path(f"<scratch>/pragmatic_{name}_choices.json")      # the decoded choices, so a scoring error loses no work
if cached.is_file():
    saved = json.loads(cached.read_text())
    valid_out, valid_picks, test_out, test_picks, t_valid, seconds = (
        {float(k): v for k, v in saved[n].items()} if isinstance(saved[n], dict) else saved[n]
        for n in ("valid_out", "valid_picks", "test_out", "test_picks", "t_valid", "seconds"))
else:
    valid_out, valid_picks = choices(data.valid)
    t_valid = time.perf_counter() - t0
    test_out, test_picks = choices(data.test)
    seconds = time.perf_counter() - t0
    cached.write_text(json.dumps({"valid_out": valid_out, "valid_picks": valid_picks, "test_out": test_out,
                                  "test_picks": test_picks, "t_valid": t_valid, "seconds": seconds}))
valid_refs = refs(data.valid)
valid_cider = {lam: fast_cider_d(p, {k: valid_refs[k] for k in p})["CIDEr-D"] for lam, p in valid_out.items()}
ok = [lam for lam in LAMBDAS if valid_cider[lam] >= valid_cider[0.0] - TOLERANCE]
chosen = max(ok)
rows = {}
with Scorer(spice="off") as scorer:
    test_refs = refs(data.test)
    for lam, preds in test_out.items():
        m = scorer.score(preds, {k: test_refs[k] for k in preds})
        sc = output_scores(preds, data.test, scorer)
        rows[str(lam)] = {"metrics": {k: m[k] for k in ("BLEU4", "CIDEr-D", "METEOR", "ROUGE-L")},
                          "speaker_listener_picks": test_picks[lam],
                          **{k: v for k, v in sc.items() if k.startswith(("unique_id", "spatial", "description",
                                                                          "dest_acc"))}}
out = {"run": str(run), "candidates": cfg.record(), "tolerance": TOLERANCE, "valid_cider": valid_cider,
       "valid_speaker_listener_picks": valid_picks, "chosen_lambda": chosen, "test": rows,
       "seconds": round(seconds, 1), "seconds_valid": round(t_valid, 1)}
(HERE / f"pragmatic_{name}.json").write_text(json.dumps(out, indent=1, default=float))
for lam in LAMBDAS:
    r = rows[str(lam)]
    print(f"λ={lam}: CIDEr-D {r['metrics']['CIDEr-D']:.1f} BLEU4 {r['metrics']['BLEU4']:.1f} "
          f"uid {r.get('unique_id_share')} spatial {r.get('spatial_share_lookalike')} / "
          f"{r.get('spatial_share_other')} true {r.get('spatial_true_share')} picks {r['speaker_listener_picks']:.1f}"
          f" valid CIDEr {valid_cider[lam]:.1f}")
print("chosen λ", chosen, "seconds", round(seconds, 1))
