# Frozen record: kept to show how the results beside it were made (last changed at commit d04dae5). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Distinct beam-search sentences per test object of one or more checkpoints (the profile's beam, object unit).
Usage: .venv/bin/python results/experiments/caps_and_validation_rate/test_distinct.py RUN/best.pt [...]"""
import sys, torch
torch.set_num_threads(1)
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data
from crt_core.training.validation import generate_sentences, object_queries
for path in sys.argv[1:]:
    model, prof, ck = load_run_model(path)
    data = prepare_run_data(prof, progress=False)
    q = object_queries(data.test)
    out = generate_sentences(model, data.store, data.vocab, q, prof.decode, torch.device('cpu'), beam=True)
    print(path, "step", ck.get("step") if isinstance(ck, dict) else "?", "test beam distinct/object %.1f%%" % (100 * len(set(out.values())) / len(out)), len(out))
