# Frozen record: kept to show how the results beside it were made (last changed at commit 83dddcd). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Usage: python run.py CRT_BEST_PT OUT_DIR DATA_DIR FEATURE_CACHE_DIR (the data: crt data synth --profile default
--seed 0, generator version 3).

Issue 15 measurement on the v3 corpus: the 8-epoch default CRT (g) seed 0 of the issue-10 curves,
reranking listener (train split, seed 1) vs evaluation listener (seed 0), λ/K chosen on valid."""
import json, sys, time
from pathlib import Path
import torch
torch.set_num_threads(1)
from crt_core.config import apply_overrides, get_profile
from crt_core.training import prepare_run_data, load_run_model
from crt_core.evaluation.listener import ListenerConfig, load_or_train_listener
from crt_core.rerank import RerankConfig, train_rerank_listener, check_listeners_independent
from crt_core.rerank_study import tune_rerank, compare_on_test
out = Path(sys.argv[2]); t0 = time.time()
profile = apply_overrides(get_profile("default"), [f"data.data_root={sys.argv[3]}",
                                                   f"features.cache_dir={sys.argv[4]}"])
data = prepare_run_data(profile); print("data", round(time.time()-t0), flush=True)
model, _, _ = load_run_model(sys.argv[1])        # best.pt of the issue-10 curve run of CRT (g) seed 0
ep = 5
eval_l, report = load_or_train_listener(profile, data, ListenerConfig(seed=0, epochs=ep), out_dir=out / "eval_listener")
rr_l, meta = train_rerank_listener(data, ListenerConfig(seed=1, epochs=ep), out_path=out / "rerank_listener" / "listener.pt")
check_listeners_independent(meta, report); print("listeners", round(time.time()-t0), flush=True)
cfg, grid = tune_rerank(model, data, rr_l, RerankConfig(max_len=profile.decode.max_len), ks=(3, 5, 8),
                        lambdas=(0.0, 1.0, 2.0, 4.0, 8.0))
print("tuned", cfg, round(time.time()-t0), flush=True)
res = compare_on_test(model, data, rr_l, eval_l, cfg, plain_beam=profile.decode.beam_size, max_len=profile.decode.max_len)
rec = {"note": "v3 synthetic default (seed 0); CRT (g) seed 0 trained 8 epochs (patience off, issue-10 curve run); "
               f"listeners {ep} epochs",
       "evaluation_listener": {"seed": report["config"]["seed"], "trained_on": report["trained_on"],
                               "valid": report["valid"], "test_references": report["test_references"]},
       "rerank_listener": {k: meta[k] for k in ("seed", "role", "trained_on", "splits_seen", "train_images_sha")},
       "chosen": cfg.record(), "grid_valid": grid, "test": res, "seconds": round(time.time()-t0)}
(out / "rerank_study.json").write_text(json.dumps(rec, indent=1, default=str))
print(json.dumps(res, indent=1, default=str))
