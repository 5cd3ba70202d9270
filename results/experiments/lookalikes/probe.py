# Frozen record: kept to show how the results beside it were made (last changed at commit e7eec9c). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: linear probes on the encoder's target slot (crt_core.experiments.encoder_probe),
trained on the train objects, balanced accuracy on the test objects: "a look-alike is in the scene" and, as the
positive control, the target's category. Writes probe.json beside this script. Run from the repository root:
    .venv/bin/python results/experiments/lookalikes/probe.py NAME=RUN [NAME=RUN ...]
"""
import json
import sys
from pathlib import Path

from crt_core.experiments.encoder_probe import labels_of, linear_probe, target_slot_states
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data

HERE = Path(__file__).parent
target = HERE / "probe.json"
out = json.loads(target.read_text()) if target.is_file() else {}    # earlier runs' rows are kept
for arg in sys.argv[1:]:
    name, run = arg.split("=", 1)
    model, profile, _ = load_run_model(Path(run) / "best.pt")
    data = prepare_run_data(profile, progress=False)
    xtr, xte = target_slot_states(model, data, data.train), target_slot_states(model, data, data.test)
    out[name] = {"run": run, **{label: linear_probe(xtr, labels_of(data.train, label), xte, labels_of(data.test, label))
                                for label in ("lookalike", "category")}}
    print(name, json.dumps(out[name]), flush=True)
target.write_text(json.dumps(out, indent=1) + "\n")
