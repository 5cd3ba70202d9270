# Frozen record: kept to show how the results beside it were made (last changed at commit d04dae5). It is not
# run by `make paper` or the tests and is not kept in step with crt_core; see README.md in this folder.
"""How much does the mean context-region feature of an image tell about the target's colour and category,
learnable from the default train split? A linear softmax probe (Adam, 300 full-batch steps, weight decay 1e-3),
its best valid NLL against the train prior's. Usage: .venv/bin/python results/experiments/caps_and_validation_rate/image_information_probe.py"""
import torch
torch.set_num_threads(1); torch.manual_seed(0)
from crt_core.config import get_profile
from crt_core.training.feeder import prepare_run_data, store_batch
from crt_core.data.records import Sample
data = prepare_run_data(get_profile('default'), progress=False)
def colour(o):
    c = o.extra['synthetic']['colours']; return c[0] if c else 'none'
cols = sorted({colour(o) for s in data.train for o in s.objects}); ci = {c: i for i, c in enumerate(cols)}
cats = sorted({o.extra['synthetic']['category'] for s in data.train for o in s.objects}); ki = {c: i for i, c in enumerate(cats)}
def xy(scenes):
    X, Yc, Yk = [], [], []
    for s in scenes:
        fb = store_batch(data.store, [Sample(s.image_file, 0, 0)], False)
        ctx = fb.region_feats[0][fb.region_roles[0] == 3]          # context regions
        m = ctx.mean(0)
        for o in s.objects:
            X.append(m); Yc.append(ci.get(colour(o), 0)); Yk.append(ki.get(o.extra['synthetic']['category'], 0))
    return torch.stack(X), torch.tensor(Yc), torch.tensor(Yk)
Xtr, Ctr, Ktr = xy(data.train); Xva, Cva, Kva = xy(data.valid)
mu, sd = Xtr.mean(0), Xtr.std(0) + 1e-6
Xtr, Xva = (Xtr - mu) / sd, (Xva - mu) / sd
for name, ytr, yva, n in (("colour", Ctr, Cva, len(cols)), ("category", Ktr, Kva, len(cats))):
    prior = torch.bincount(ytr, minlength=n).float() + 1; prior = (prior / prior.sum()).log()
    base = float(-prior[yva].mean())
    lin = torch.nn.Linear(Xtr.shape[1], n); opt = torch.optim.Adam(lin.parameters(), 1e-3, weight_decay=1e-3)
    best = 9
    for ep in range(300):
        opt.zero_grad(); loss = torch.nn.functional.cross_entropy(lin(Xtr), ytr); loss.backward(); opt.step()
        with torch.no_grad(): best = min(best, float(torch.nn.functional.cross_entropy(lin(Xva), yva)))
    print(name, "prior NLL %.3f  linear probe on mean context feature (valid) %.3f  gain %.3f nats" % (base, best, base - best))
