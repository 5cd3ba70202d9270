"""Issue 25, short experiment: true-versus-flipped direction preference (crt_core.experiments.direction_preference)
of runs on the test references of look-alike targets that say a direction. Writes direction.json beside this
script. Run from the repository root:
    .venv/bin/python results/experiments/issue25_disambiguation/direction.py NAME=RUN [NAME=RUN ...]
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
