# Frozen record: kept to show how the results beside it were made (last changed at commit d04dae5). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""Does a run's model use its image? Mean NLL per valid sentence (first 600) with each sample's own features
and with the features of the next valid image (same object index modulo its count).
Usage: .venv/bin/python results/experiments/caps_and_validation_rate/image_swap_nll.py RUN/best.pt"""
import sys, torch
torch.set_num_threads(2)
from crt_core.training.evaluate import load_run_model
from crt_core.training.feeder import prepare_run_data, store_batch, encode_instructions, instructions_of, GRID_METHODS
from crt_core.training.objective import caption_loss
from crt_core.data.records import Sample
path = sys.argv[1]
model, prof, _ = load_run_model(path)
data = prepare_run_data(prof, progress=False)
scenes = data.valid
samples = [Sample(s.image_file, oi, ii) for s in scenes for oi, o in enumerate(s.objects) for ii in range(len(o.instructions))][:600]
sents = instructions_of(scenes, samples)
tok = encode_instructions(data.vocab, sents)
g = torch.Generator().manual_seed(0)
# shuffle = sample of another image, same object index if possible
files = sorted({s.image_file for s in scenes}); nxt = {f: files[(i+1) % len(files)] for i, f in enumerate(files)}
nobj = {s.image_file: len(s.objects) for s in scenes}
shuf = [Sample(nxt[s.image_file], s.object_index % nobj[nxt[s.image_file]], 0) for s in samples]
model.eval()
grid = model.config.method in GRID_METHODS
with torch.no_grad():
    for name, ss in (("real", samples), ("other image", shuf)):
        tot = 0.0
        for i in range(0, len(ss), 64):
            fb = store_batch(data.store, ss[i:i+64], grid)
            t = tok[i:i+64]; L = int((t != 0).sum(1).max()); t = t[:, :L]
            out = model(fb, t[:, :-1])
            tot += float(caption_loss(out.logits, t[:, 1:])) * len(t)
        print(path, name, "NLL/sentence", round(tot / len(ss), 3))
