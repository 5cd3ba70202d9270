# Frozen record: kept to show how the results beside it were made (last changed at commit e7eec9c). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: true-versus-flipped direction preference (crt_core.experiments.direction_preference)
of runs on the test references of look-alike targets that say a direction. Writes direction.json beside this
script. Run from the repository root:
    .venv/bin/python results/experiments/lookalikes/direction.py NAME=RUN [NAME=RUN ...]
"""
import json
import sys
from pathlib import Path

from crt_core.experiments.direction_preference import direction_preference
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data

HERE = Path(__file__).parent
target = HERE / "direction.json"
out = json.loads(target.read_text()) if target.is_file() else {}    # earlier runs' rows are kept
for arg in sys.argv[1:]:
    name, run = arg.split("=", 1)
    model, profile, _ = load_run_model(Path(run) / "best.pt")
    data = prepare_run_data(profile, progress=False)
    out[name] = {"run": run, **direction_preference(model, data, data.test)}
    print(name, out[name], flush=True)
target.write_text(json.dumps(out, indent=1) + "\n")
