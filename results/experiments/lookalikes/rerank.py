# Frozen record: kept to show how the results beside it were made (last changed at commit c2e827b). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: listener reranking of beams plus ten samples with a reward-style listener.

For RUN (best.pt) and LISTENER (a train-only listener checkpoint, seed 1): the candidates of every valid and
test object are the 3 final beams and 10 nucleus samples (top_p 0.9, seed 0; crt_core.decoding.rerank); each is
scored by speaker + λ · log p_listener(target, destination). λ is chosen on the valid split by the listener's
own both-right share, within 10% of plain beam's valid CIDEr-D (crt_core.experiments.rerank_study.tune_rerank
with K = 3); the test split is then scored by unique identification of look-alike targets (with the paired image
bootstrap against plain beam) and CIDEr-D. The identification checker only scores; it never chooses.
Writes rerank_<name>.json beside this script. Run from the repository root:
    .venv/bin/python results/experiments/lookalikes/rerank.py RUN LISTENER name
"""
import dataclasses
import json
import sys
import time
from pathlib import Path

from crt_core.data.splits import references_of
from crt_core.decoding.rerank import RerankConfig, rerank_select
from crt_core.evaluation.metrics import fast_cider_d
from crt_core.experiments.rerank_runs import RERANK_SAMPLES
from crt_core.experiments.rerank_study import candidate_table, tune_rerank, unique_identification_gain
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data
from crt_core.training.listener import load_rerank_listener

HERE = Path(__file__).parent


def choose(table, lam):
    """Chosen sentence per key and the reranking listener's both-right share (x100) on them (as rerank_study)."""
    idx = rerank_select(table["speaker"], table["listener"], table["valid"], lam)[:, 0]
    preds = {k: row[j] for k, row, j in zip(table["keys"], table["sentences"], idx.tolist())}
    return preds, 100.0 * float(table["listener_ok"].gather(1, idx[:, None]).float().mean())


run, listener_path, name = Path(sys.argv[1]), Path(sys.argv[2]), sys.argv[3]
model, profile, _ = load_run_model(run / "best.pt")
data = prepare_run_data(profile, progress=False)
listener, meta = load_rerank_listener(listener_path, data.vocab)
t0 = time.perf_counter()
base = RerankConfig(rerank_candidates=3, rerank_samples=RERANK_SAMPLES, max_len=profile.decode.max_len, seed=0)
chosen, grid = tune_rerank(model, data, listener, base, ks=(3,), lambdas=(0.0, 0.5, 1.0, 2.0, 4.0, 8.0),
                           plain_beam=profile.decode.beam_size)
plain = candidate_table(model, data, data.test, listener, dataclasses.replace(base, rerank_samples=0))
table = candidate_table(model, data, data.test, listener, base)
plain_preds, _ = choose(plain, 0.0)
reranked, acc = choose(table, chosen.rerank_lambda)
refs = references_of(data.test)
gain = unique_identification_gain(reranked, plain_preds, data.test)
gain.pop("hits")
out = {"run": str(run), "listener": str(listener_path), "listener_meta": meta, "chosen_lambda": chosen.rerank_lambda,
       "valid_grid": grid, "test": {"plain_CIDEr-D": fast_cider_d(plain_preds, refs)["CIDEr-D"],
                                    "reranked_CIDEr-D": fast_cider_d(reranked, refs)["CIDEr-D"],
                                    "reranked_listener_both": acc, **gain},
       "seconds": round(time.perf_counter() - t0, 1)}
print(json.dumps(out["test"], indent=1), "lambda", out["chosen_lambda"])
(HERE / f"rerank_{name}.json").write_text(json.dumps(out, indent=1, default=str) + "\n")
