"""SAT and ABEN: shapes, cached == full-prefix decoding, the auxiliary losses, input checks, overfitting."""
from __future__ import annotations

from pathlib import Path

import pytest
import torch
import torch.nn.functional as F

from crt_core.config import ABENConfig, LSTMDecoderConfig, ModelConfig, SATConfig
from crt_core.data.vocab import BOS_ID, EOS_ID, PAD_ID
from crt_core.models.aben import ABEN, attention_branch_loss, bag_of_words, box_coverage_map
from crt_core.models.base import FeatureBatch, map_state
from crt_core.models.lstm_attention import doubly_stochastic_penalty
from crt_core.models.sat import SAT

VOCAB = 16
GRID_H, GRID_W, FEAT = 3, 4, 8
MODELS = {"sat": SAT, "aben": ABEN}


def tiny_config(method: str, dropout: float = 0.0, doubly_stochastic: float = 1.0, att_loss: float = 1.0,
                box_inputs: bool = False) -> ModelConfig:
    return ModelConfig(method=method, feat_dim=FEAT, dropout=dropout, vocab_size=VOCAB, max_len=10,
                       lstm=LSTMDecoderConfig(hidden_dim=32, att_dim=16, embed_dim=16),
                       sat=SATConfig(doubly_stochastic), aben=ABENConfig(att_loss, box_inputs))


def make_batch(batch_size: int, seed: int = 0, dtype: torch.dtype = torch.float32) -> FeatureBatch:
    g = torch.Generator().manual_seed(seed)
    x0y0 = torch.rand(batch_size, 2, generator=g) * 0.6
    wh = 0.1 + torch.rand(batch_size, 2, generator=g) * 0.3
    return FeatureBatch(
        region_feats=torch.randn(batch_size, 3, FEAT, generator=g, dtype=dtype),
        region_boxes=torch.rand(batch_size, 3, 4, generator=g, dtype=dtype),
        region_roles=torch.tensor([[1, 2, 3]] * batch_size),
        grid=torch.randn(batch_size, GRID_H, GRID_W, FEAT, generator=g, dtype=dtype).relu(),
        target_feat=torch.randn(batch_size, FEAT, generator=g, dtype=dtype),
        target_box=torch.cat([x0y0, x0y0 + wh], dim=-1).to(dtype),
    )


def make_tokens(batch_size: int, length: int, seed: int = 0) -> torch.Tensor:
    """[BOS w... EOS PAD...] of varied lengths, (B, length)."""
    g = torch.Generator().manual_seed(seed)
    rows = []
    for b in range(batch_size):
        n_words = 2 + b % (length - 3)
        words = torch.randint(4, VOCAB, (n_words,), generator=g).tolist()
        row = [BOS_ID] + words + [EOS_ID]
        rows.append(row + [PAD_ID] * (length - len(row)))
    return torch.tensor(rows)


def build(method: str, seed: int = 0, deep_output: bool = True, **kw):
    torch.manual_seed(seed)
    return MODELS[method](tiny_config(method, **kw), deep_output=deep_output)


@pytest.mark.parametrize("method", ["sat", "aben"])
def test_shapes_dtypes_and_batch_first_state(method):
    model = build(method, dropout=0.1)
    batch, tokens = make_batch(3), make_tokens(3, 7)
    out = model(batch, tokens)
    assert out.logits.shape == (3, 7, VOCAB) and out.logits.dtype == torch.float32
    assert out.aux_loss.shape == () and torch.isfinite(out.aux_loss) and out.aux_loss.item() > 0
    state = model.encode(batch)
    map_state(state, lambda t: (assert_batch_first(t, 3), t)[1])
    logits, cache = model.decode_step(tokens[:, 0], 0, state, None)
    assert logits.shape == (3, VOCAB)
    assert set(cache) == {"h", "c", "attention"}
    assert cache["h"].shape == (3, 32) and cache["attention"].shape == (3, GRID_H * GRID_W)
    torch.testing.assert_close(cache["attention"].sum(-1), torch.ones(3))
    # Both losses backpropagate into every parameter (the decoder via logits, ABEN's branch via both).
    (F.cross_entropy(out.logits.flatten(0, 1), tokens.flatten(), ignore_index=PAD_ID) + out.aux_loss).backward()
    no_grad = [n for n, p in model.named_parameters() if p.grad is None or not p.grad.abs().sum() > 0]
    assert no_grad == []


def assert_batch_first(t: torch.Tensor, batch_size: int) -> None:
    assert t.shape[0] == batch_size, f"state tensor of shape {tuple(t.shape)} is not batch-first"


@pytest.mark.parametrize("method", ["sat", "aben"])
@pytest.mark.parametrize("deep_output", [True, False])
def test_cached_steps_equal_full_prefix_after_beam_reorder(method, deep_output):
    """decode_step with carried (h, c) == decode_prefix, also after beam-style repeat + reorder on dim 0."""
    model = build(method, dropout=0.3, deep_output=deep_output).double().eval()
    batch, tokens = make_batch(2, dtype=torch.float64), make_tokens(2, 6)
    state = model.encode(batch)
    # Repeat each sample for 3 beams, then reorder beams half-way, as beam search does.
    beams = torch.arange(2).repeat_interleave(3)                     # (6,)
    state = map_state(state, lambda t: t.index_select(0, beams))
    tokens = tokens.index_select(0, beams)
    tokens[:, 3:] = torch.randint(4, VOCAB, (6, 3), generator=torch.Generator().manual_seed(1))
    reorder = torch.tensor([2, 0, 1, 5, 5, 3])
    cache, stepped = None, []
    for t in range(tokens.shape[1]):
        if t == 3:
            cache = map_state(cache, lambda x: x.index_select(0, reorder))
            stepped = [s.index_select(0, reorder) for s in stepped]
            tokens = tokens.clone()
            tokens[:, :3] = tokens[:, :3].index_select(0, reorder)
            state = map_state(state, lambda x: x.index_select(0, reorder))
        logits, cache = model.decode_step(tokens[:, t], t, state, cache)
        stepped.append(logits)
    full = model.decode_prefix(state, tokens)
    torch.testing.assert_close(torch.stack(stepped, dim=1), full, rtol=0, atol=1e-10)


def test_sat_decode_prefix_matches_the_equations_written_out():
    """Two steps of Xu et al. eq. 1-7 by hand from the weights, with (h, c) carried, == decode_prefix."""
    model = build("sat").double().eval()
    batch, tokens = make_batch(2, dtype=torch.float64), make_tokens(2, 6)
    core, init = model.core, model.init_state
    a = batch.grid.flatten(1, 2)                                      # (B, L, D)
    h = torch.tanh(init.init_h(a.mean(1)))
    c = torch.tanh(init.init_c(a.mean(1)))
    expected = []
    for t in range(2):
        emb = core.embed.weight[tokens[:, t]]
        e = torch.tanh(a @ core.att_feat.weight.T + core.att_feat.bias + (h @ core.att_hidden.weight.T)[:, None])
        alpha = torch.softmax(e @ core.att_score, dim=-1)
        beta = torch.sigmoid(h @ core.gate.weight.T + core.gate.bias)
        z = beta * (alpha[..., None] * a).sum(1)
        gates = (torch.cat([emb, z], -1) @ core.lstm.weight_ih.T + core.lstm.bias_ih + h @ core.lstm.weight_hh.T
                 + core.lstm.bias_hh)
        i, f, g, o = gates.chunk(4, dim=-1)                           # PyTorch's LSTM gate order
        c = torch.sigmoid(f) * c + torch.sigmoid(i) * torch.tanh(g)
        h = torch.sigmoid(o) * torch.tanh(c)
        pre = torch.tanh(emb + core.out_hidden(h) + core.out_context(z))
        expected.append(core.out_vocab(pre))
    got = model.decode_prefix(model.encode(batch), tokens[:, :2])
    torch.testing.assert_close(got, torch.stack(expected, dim=1), rtol=0, atol=1e-10)


def test_doubly_stochastic_zero_when_each_region_sums_to_one():
    L = 5
    alphas = torch.eye(L).unsqueeze(0).repeat(2, 1, 1)               # step t attends region t only
    mask = torch.ones(2, L, dtype=torch.bool)
    assert doubly_stochastic_penalty(alphas, mask).item() == 0.0
    # A permutation of regions over time still covers each region exactly once.
    assert doubly_stochastic_penalty(alphas[:, torch.randperm(L)], mask).item() == 0.0
    # Extra padded steps do not count, whatever they attend to.
    padded = torch.cat([alphas, torch.softmax(torch.randn(2, 3, L), -1)], dim=1)
    pad_mask = torch.cat([mask, torch.zeros(2, 3, dtype=torch.bool)], dim=1)
    assert doubly_stochastic_penalty(padded, pad_mask).item() == 0.0
    # Otherwise positive, and equal to λ mean_i (1 − Σ_t α_ti)^2 (mean over cells, as the reference code)
    # averaged over the batch.
    rand = torch.softmax(torch.randn(2, 4, L), -1)
    expected = 0.5 * ((1 - rand.sum(1)) ** 2).mean(-1).mean()
    got = doubly_stochastic_penalty(rand, torch.ones(2, 4, dtype=torch.bool), weight=0.5)
    assert got.item() > 0
    torch.testing.assert_close(got, expected)


def test_sat_aux_loss_is_weighted_nonnegative_and_ignores_padding_steps():
    model = build("sat", doubly_stochastic=2.0).eval()
    batch, tokens = make_batch(3), make_tokens(3, 6)
    state = model.encode(batch)
    model.decode_prefix(state, tokens)
    aux = model.aux_loss(state)
    alphas = state["aux"]["alphas"]                                   # (B, T, L)
    mask = tokens != PAD_ID
    torch.testing.assert_close(aux, 2.0 * ((1 - (alphas * mask[..., None]).sum(1)) ** 2).mean(-1).mean())
    assert aux.item() >= 0
    longer = torch.cat([tokens, torch.full((3, 4), PAD_ID)], dim=1)
    model.decode_prefix(state, longer)
    torch.testing.assert_close(model.aux_loss(state), aux)
    with pytest.raises(RuntimeError, match="decode_prefix"):
        model.aux_loss(model.encode(batch))


def test_aben_bag_of_words_and_branch_loss():
    tokens = torch.tensor([[BOS_ID, 5, 7, 5, EOS_ID, PAD_ID], [BOS_ID, 3, 9, EOS_ID, PAD_ID, PAD_ID]])
    bow = bag_of_words(tokens, VOCAB)
    assert bow[0].nonzero().flatten().tolist() == [5, 7]
    assert bow[1].nonzero().flatten().tolist() == [9]                # <unk> (3) is not a word to predict
    logits = torch.randn(2, VOCAB)
    expected = 0.7 * F.binary_cross_entropy_with_logits(logits, bow, reduction="none").sum(-1).mean()
    torch.testing.assert_close(attention_branch_loss(logits, bow, 0.7), expected)
    model = build("aben", att_loss=0.7)
    state = model.encode(make_batch(2))
    model.decode_prefix(state, tokens)
    torch.testing.assert_close(model.aux_loss(state), attention_branch_loss(state["bow_logits"], bow, 0.7))


def test_box_coverage_map():
    whole = box_coverage_map(torch.tensor([[0.0, 0.0, 1.0, 1.0]]), 3, 4)
    torch.testing.assert_close(whole, torch.ones(1, 12))
    one_cell = box_coverage_map(torch.tensor([[0.25, 1 / 3, 0.5, 2 / 3]]), 3, 4)  # row 1, column 1
    expected = torch.zeros(1, 12)
    expected[0, 1 * 4 + 1] = 1.0
    torch.testing.assert_close(one_cell, expected)
    half = box_coverage_map(torch.tensor([[0.0, 0.0, 0.125, 1 / 3]]), 3, 4)     # half of cell (0, 0)
    assert abs(half[0, 0].item() - 0.5) < 1e-6 and half[0, 1:].abs().sum() == 0


@pytest.mark.parametrize("method,box_inputs", [("sat", False), ("aben", False), ("aben", True)])
def test_inputs_each_method_reads(method, box_inputs):
    """SAT sees the grid only; ABEN the grid and the target crop (its box only with the optional
    aben_box_inputs); neither the regions (where the destination is)."""
    model = build(method, box_inputs=box_inputs).eval()
    batch, tokens = make_batch(2), make_tokens(2, 6)
    base = model(batch, tokens).logits

    def changed(**fields) -> bool:
        other = FeatureBatch(**{**batch.__dict__, **fields})
        return not torch.allclose(model(other, tokens).logits, base)

    assert not changed(region_feats=torch.randn(2, 3, FEAT), region_boxes=torch.rand(2, 3, 4))
    assert changed(grid=batch.grid.flip(1) * 0.5)
    assert changed(target_feat=torch.randn(2, FEAT)) == (method == "aben")
    assert changed(target_box=torch.tensor([[0.6, 0.6, 0.9, 0.9]] * 2)) == box_inputs


@pytest.mark.parametrize("method", ["sat", "aben"])
def test_bad_inputs_raise_clear_errors(method):
    model = build(method)
    batch = make_batch(2)
    with pytest.raises(ValueError, match="batch.grid is missing"):
        model.encode(FeatureBatch(**{**batch.__dict__, "grid": None}))
    with pytest.raises(ValueError, match=r"batch.grid must be \(B, Hg, Wg, 8\)"):
        model.encode(FeatureBatch(**{**batch.__dict__, "grid": torch.zeros(2, 3, 4, 5)}))
    nan_grid = batch.grid.clone()
    nan_grid[0, 0, 0, 0] = float("nan")
    with pytest.raises(ValueError, match="NaN"):
        model.encode(FeatureBatch(**{**batch.__dict__, "grid": nan_grid}))
    with pytest.raises(ValueError, match=r"tokens: ids must lie in \[0, 16\)"):
        model.decode_prefix(model.encode(batch), torch.tensor([[BOS_ID, VOCAB]] * 2))
    with pytest.raises(ValueError, match="vocab_size"):
        MODELS[method](ModelConfig(method=method))
    if method == "aben":
        with pytest.raises(ValueError, match="batch.target_feat missing"):
            model.encode(FeatureBatch(**{**batch.__dict__, "target_feat": None}))
        with pytest.raises(ValueError, match=r"batch.target_box must be \(2, 4\)"):
            build(method, box_inputs=True).encode(FeatureBatch(**{**batch.__dict__,
                                                                       "target_box": torch.zeros(2, 2)}))


def test_no_hard_coded_device():
    root = Path(__file__).resolve().parents[1] / "crt_core" / "models"
    for name in ("sat.py", "aben.py", "lstm_attention.py"):
        assert "cuda" not in (root / name).read_text(encoding="utf-8"), name


# --- overfitting with the generic decoders -------------------------------------------------------------------

def words_of(ids: torch.Tensor) -> list[int]:
    """Decoded ids → the words before the first EOS (BOS/PAD dropped)."""
    out = []
    for i in ids.tolist():
        if i == EOS_ID:
            break
        if i not in (BOS_ID, PAD_ID):
            out.append(i)
    return out


def overfit_set(method: str) -> tuple[FeatureBatch, torch.Tensor]:
    batch, tokens = make_batch(4, seed=3), make_tokens(4, 8, seed=3)
    if method == "aben":
        # Samples 0 and 1 share one image: only the target tells their sentences apart.
        batch.grid[1] = batch.grid[0]
    return batch, tokens


def train_until_greedy_reproduces(model, batch, tokens, steps: int = 400) -> bool:
    from crt_core.decoding.search import greedy_decode

    targets = [words_of(row) for row in tokens]
    opt = torch.optim.Adam(model.parameters(), lr=1e-2)
    for step in range(steps):
        model.train()
        out = model(batch, tokens[:, :-1])
        nll = F.cross_entropy(out.logits.flatten(0, 1), tokens[:, 1:].flatten(), ignore_index=PAD_ID,
                              reduction="sum") / tokens.shape[0]                          # CRT paper eq. (13)
        opt.zero_grad()
        (nll + out.aux_loss).backward()
        opt.step()
        if step % 25 == 24:
            model.eval()
            with torch.no_grad():
                decoded = greedy_decode(model, batch, max_len=10)
            if [words_of(row) for row in decoded] == targets:
                return True
    return False


@pytest.mark.parametrize("method", ["sat", "aben"])
def test_overfits_four_samples_and_beam1_equals_greedy(method):
    from crt_core.decoding.search import beam_search, greedy_decode

    model = build(method, seed=0)
    batch, tokens = overfit_set(method)
    assert train_until_greedy_reproduces(model, batch, tokens), f"{method} did not overfit 4 samples"
    model.eval()
    with torch.no_grad():
        greedy = greedy_decode(model, batch, max_len=10)
        beam1 = beam_search(model, batch, beam_size=1, max_len=10)
        beam1_nocache = beam_search(model, batch, beam_size=1, max_len=10, use_cache=False)
    assert [words_of(r) for r in beam1] == [words_of(r) for r in greedy]
    assert [words_of(r) for r in beam1_nocache] == [words_of(r) for r in greedy]
    # Wider beams on an overfit model still find the memorised sentences.
    with torch.no_grad():
        beam3 = beam_search(model, batch, beam_size=3, max_len=10)
    assert [words_of(r) for r in beam3] == [words_of(r) for r in tokens]
    # The decoder's attention over the grid comes back per generated step (decoding's capture convention).
    tokens_out, attention = greedy_decode(model, batch, max_len=10, return_attention=True)
    assert attention.shape == (*tokens_out.shape, GRID_H * GRID_W)
    live = tokens_out != PAD_ID
    torch.testing.assert_close(attention.sum(-1)[live], torch.ones(int(live.sum())))


def _aben_reference_logits(model: ABEN, batch: FeatureBatch, tokens: torch.Tensor):
    """ABEN as its module docstring writes it: word maps built, the modulated map a'_i materialised."""
    from crt_core.models.aben import modulate

    feats = batch.grid.flatten(1, 2)                                           # (B, L, D)
    code_in = torch.cat([batch.target_feat, batch.target_box], -1) if model.box_inputs else batch.target_feat
    code = torch.tanh(model.target_code(code_in))
    box_map = box_coverage_map(batch.target_box, GRID_H, GRID_W) if model.box_inputs else None
    bow, att = model.branch.forward_reference(feats, code, box_map)
    modulated = modulate(feats, att)
    h, c = model.init_state(torch.cat([modulated.mean(dim=1), code], dim=-1))
    proj = model.core.project_features(modulated)
    logits = []
    for t in range(tokens.shape[1]):
        step_logits, h, c, _ = model.core.step(tokens[:, t], h, c, modulated, proj, extra=code)
        logits.append(step_logits)
    return torch.stack(logits, dim=1), bow


@pytest.mark.parametrize("box_inputs", [False, True])
def test_aben_fast_path_equals_the_written_out_reference(box_inputs):
    """The fast attention branch (no (B, L, V) word maps) and the gain on the decoder's weights (no modulated
    map) give the reference's logits, branch scores and gradients, at every real (non-PAD) input position:
    positions after a sentence's end predict nothing (AttentionLSTMCore.teacher_forced freezes their state)."""
    model = build("aben", box_inputs=box_inputs)
    batch, tokens = make_batch(3), make_tokens(3, 7)
    real = tokens != PAD_ID
    grads = []
    for path in ("fast", "reference"):
        model.zero_grad()
        if path == "fast":
            state = model.encode(batch)
            logits, bow = model.decode_prefix(state, tokens), state["bow_logits"]
        else:
            logits, bow = _aben_reference_logits(model, batch, tokens)
        logits = logits[real]
        (logits.square().mean() + bow.sigmoid().sum()).backward()
        grads.append({n: p.grad.clone() for n, p in model.named_parameters() if p.grad is not None})
        if path == "fast":
            fast_logits, fast_bow = logits.detach(), bow.detach()
    assert torch.allclose(fast_logits, logits.detach(), atol=1e-5)
    assert torch.allclose(fast_bow, bow.detach(), atol=1e-5)
    assert grads[0].keys() == grads[1].keys()
    for name in grads[0]:
        assert torch.allclose(grads[0][name], grads[1][name], atol=1e-5, rtol=1e-4), name


@pytest.mark.parametrize("method", ["sat", "aben"])
@pytest.mark.parametrize("deep_output", [True, False])
def test_teacher_forced_fast_path_equals_step_by_step_reference(method, deep_output):
    """decode_prefix (AttentionLSTMCore.teacher_forced: hoisted input/output layers, rows sorted by length,
    deferred weight gradients) == stepwise_prefix (AttentionLSTMCore.step at every position): the logits and α
    at every real position, the caption + auxiliary loss and every parameter's gradient, in float64."""
    from crt_core.models.lstm_attention import prefix_inputs, stepwise_prefix
    from crt_core.training.objective import caption_loss

    model = build(method, deep_output=deep_output).double()
    batch, seq = make_batch(5, seed=3, dtype=torch.float64), make_tokens(5, 9, seed=3)
    seq = seq[torch.tensor([2, 0, 4, 1, 3])]                 # lengths unsorted, so the sort and its undo matter
    tokens_in, tokens_out = seq[:, :-1], seq[:, 1:]
    real = tokens_in != PAD_ID
    results = []
    for fast in (True, False):
        model.zero_grad()
        state = model.encode(batch)
        if fast:
            logits = model.decode_prefix(state, tokens_in)
            alphas = state["aux"]["alphas"] if method == "sat" else None
        else:
            logits, alphas = stepwise_prefix(model.core, tokens_in, **prefix_inputs(state))
            if method == "sat":
                state["aux"] = {"alphas": alphas, "step_mask": real}
            else:
                state["aux"] = {"bow_target": bag_of_words(tokens_in, VOCAB)}
        loss = caption_loss(logits.double(), tokens_out) + model.aux_loss(state)
        loss.backward()
        grads = {name: p.grad.clone() for name, p in model.named_parameters() if p.grad is not None}
        results.append((logits[real].detach(), None if alphas is None else alphas[real].detach(), loss.detach(), grads))
    (fast_logits, fast_alpha, fast_loss, fast_grads), (ref_logits, ref_alpha, ref_loss, ref_grads) = results
    torch.testing.assert_close(fast_logits, ref_logits, rtol=0, atol=1e-12)
    if method == "sat":
        torch.testing.assert_close(fast_alpha, ref_alpha, rtol=0, atol=1e-12)
    # caption_loss computes its softmax in float32, so the loss and gradients agree to float32 rounding
    torch.testing.assert_close(fast_loss, ref_loss, rtol=1e-6, atol=1e-6)
    assert set(fast_grads) == set(ref_grads)
    for name in ref_grads:
        torch.testing.assert_close(fast_grads[name], ref_grads[name], rtol=1e-5, atol=1e-6, msg=name)


def test_decoding_projects_each_images_grid_once_with_the_same_values():
    """lstm_attention.grid_linear under no_grad projects a row equal to the one before it once; every row equals
    the plain product's, and ABEN's and SAT's encodings are the same with and without it."""
    import dataclasses

    import torch.nn.functional as F

    from crt_core.bench.training import synthetic_batch
    from crt_core.config import ModelConfig
    from crt_core.models import build_model
    from crt_core.models.lstm_attention import grid_linear

    g = torch.Generator().manual_seed(0)
    rows = torch.randn(3, 49, 64, generator=g)
    feats = rows[torch.tensor([0, 0, 0, 1, 2, 2])]                                    # 3 images, 6 objects
    w, b = torch.randn(16, 64, generator=g), torch.randn(16, generator=g)
    with torch.no_grad():
        fast = grid_linear(feats, w, b)
    assert torch.allclose(fast, F.linear(feats, w, b), rtol=1e-6, atol=1e-6)
    assert torch.equal(fast[0], fast[2]) and torch.equal(grid_linear(feats[:1], w, b), F.linear(feats[:1], w, b))
    for method in ("aben", "sat"):
        cfg = dataclasses.replace(ModelConfig(), method=method, vocab_size=50, feat_dim=64,
                                  lstm=LSTMDecoderConfig(hidden_dim=32, att_dim=16, embed_dim=16))
        model = build_model(cfg).eval()
        batch, _, _ = synthetic_batch(6, 8, 64, (7, 7), torch.device("cpu"))
        batch.grid = batch.grid[torch.tensor([0, 0, 0, 1, 2, 2])]
        with torch.no_grad():
            deduped = model.encode(batch)
        with torch.enable_grad():
            plain = model.encode(batch)
        for key in ("feats_proj", "h0", "c0"):
            assert torch.allclose(deduped[key], plain[key].detach(), rtol=1e-5, atol=1e-6), (method, key)
