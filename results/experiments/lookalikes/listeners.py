# Frozen record: kept to show how the results beside it were made (last changed at commit c2e827b). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Issue 25, short experiment: can a reward listener resolve the references' spatial expressions?

Trains reranking-style listeners on the default profile's train split only (seed 1, never the evaluation
listener's seed 0): one that sees every object's box x_G (the default), a control without object boxes (it
cannot know where an object is), with "word", one whose objects each attend over the words and, with
"lookalike", one that also sees where each object's look-alikes lie (models.listener.lookalike_offsets). Reports each one's target accuracy on all test references of look-alike
targets that carry a spatial expression, on all look-alike references, and on all test references.
Writes listeners_<variants>_e<epochs>.json beside this script. Run from the repository root:
    .venv/bin/python results/experiments/lookalikes/listeners.py [epochs] [boxes,blind,word,lookalike]
"""
import dataclasses
import json
import sys
import time
from pathlib import Path

from crt_core.config import get_profile
from crt_core.evaluation.target_check import synthetic_meta
from crt_core.experiments.listener_runs import spatial_lookalike_examples
from crt_core.features.listener_batch import examples_from_scenes
from crt_core.models.listener import ListenerConfig
from crt_core.training import prepare_run_data
from crt_core.training.listener import RERANK_LISTENER_SEED, listener_accuracy, save_listener, train_listener

HERE = Path(__file__).parent
epochs = int(sys.argv[1]) if len(sys.argv) > 1 else 10
data = prepare_run_data(get_profile("default"), progress=False)
train = examples_from_scenes(data.train)
sets = {"test: look-alike references with a spatial expression": spatial_lookalike_examples(data.test),
        "test: all look-alike references": [e for e in examples_from_scenes(data.test)
                                            if synthetic_meta(next(s for s in data.test
                                                                   if s.image_file == e.image_file)
                                                              .objects[e.target].extra).get("ambiguous")],
        "test: all references": examples_from_scenes(data.test),
        "valid: look-alike references with a spatial expression": spatial_lookalike_examples(data.valid)}
out = {"epochs": epochs, "train_examples": len(train), "sets": {k: len(v) for k, v in sets.items()}, "listeners": {}}
VARIANTS = {"boxes": ("with object boxes", {"object_boxes": True}),
            "blind": ("without object boxes (control)", {"object_boxes": False}),
            "word": ("with object boxes and word attention", {"object_boxes": True, "word_attention": True}),
            "lookalike": ("with object boxes, word attention and look-alike offsets",
                          {"object_boxes": True, "word_attention": True, "lookalike_offsets": True})}
chosen = sys.argv[2].split(",") if len(sys.argv) > 2 else ["boxes", "blind"]
for key in chosen:
    name, fields = VARIANTS[key]
    boxes = fields["object_boxes"]
    cfg = dataclasses.replace(ListenerConfig(seed=RERANK_LISTENER_SEED), epochs=epochs, **fields)
    t0 = time.perf_counter()
    listener, losses = train_listener(train, data.store, data.vocab, cfg)
    row = {"config": dataclasses.asdict(cfg), "train_seconds": round(time.perf_counter() - t0, 1),
           "epoch_losses": [round(v, 4) for v in losses]}
    for set_name, examples in sets.items():
        row[set_name] = listener_accuracy(listener, examples, data.store, data.vocab)["target_accuracy"]
    out["listeners"][name] = row
    if boxes:
        save_listener(Path(f"<scratch>/reward_listener_{key}.pt"), listener, data.vocab,
                      {"role": "reward listener (SCST), issue 25 experiment", "seed": cfg.seed,
                       "splits_seen": ["train"], "config": dataclasses.asdict(cfg)})
    print(name, json.dumps({k: v for k, v in row.items() if k.startswith(("test", "valid"))}), flush=True)
(HERE / f"listeners_{'_'.join(chosen)}_e{epochs}.json").write_text(json.dumps(out, indent=1) + "\n")
