"""Self-critical sequence training (SCST) after cross-entropy, with a discriminability reward (ours, not the
paper's: the paper trains CRT with cross-entropy only).

Rennie et al. 2017, "Self-critical sequence training for image captioning", as ruotianluo/self-critical.pytorch
runs it: for each object, sample K sentences from the model, decode the greedy sentence as the baseline, and
minimise

    L(θ) = − 1/(B·K) Σ_b Σ_k (r(w^{b,k}) − r(ŵ^b)) · log p_θ(w^{b,k} | x_b)          (:func:`scst_loss`)

so that samples better than the model's own greedy output become more likely and worse ones less
(``baseline="greedy"``). ``baseline="mean"`` uses instead, for each sample, the mean reward of the object's other
K − 1 samples (Luo 2020): on the default profile the greedy baseline collapsed the model within one epoch (valid
reward 0.95 → 0.09; samples at temperature 1 score far below the greedy sentence, so nearly every advantage is
negative), which is why the option exists. The reward
(:class:`ScstReward`) is

    r(w) = CIDEr-D(w; references) + λ · p_listener(target | w, scene)

CIDEr-D with the training corpus's document frequencies (:class:`crt_core.evaluation.cider_reward.CiderReward`)
and the probability that a listener picks the true target among the scene's objects (a discriminability reward,
Luo et al. 2018, "Discriminability objective for training descriptive captions"). The reward listener is trained
on the train split only and is never the evaluation listener; the identification checker
(:mod:`crt_core.evaluation.identification`) is never used here.

:func:`sequence_logprob` teacher-forces the model on its own samples, so the gradient flows through the same
``forward`` as cross-entropy training; sampling itself runs without gradient (:func:`sample_decode`).
"""
from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import Tensor

from crt_core.config import MAX_LEN
from crt_core.errors import UserError
from crt_core.data.vocab import BOS_ID, PAD_ID, Vocabulary, tokenize
from crt_core.decoding.rerank import Query
from crt_core.decoding.search import greedy_decode, sample_decode
from crt_core.evaluation.cider_reward import CiderReward
from crt_core.features.listener_batch import ListenerExample, collate, listener_inputs
from crt_core.models.base import CaptionModel, FeatureBatch
from crt_core.stage_timing import SCST_STEPS, VALIDATION, stage
from crt_core.training.checkpoint import load_checkpoint, save_checkpoint
from crt_core.training.validation import queries_of


@dataclass
class ScstConfig:
    """Saved with every SCST checkpoint."""

    epochs: int = 2
    samples: int = 5                 # K sampled sentences per object and step
    lr: float = 5e-5                 # self-critical.pytorch's SCST learning rate for transformers
    batch_size: int = 15             # objects per step
    listener_weight: float = 0.0     # λ of the discriminability term (0: CIDEr-D only, Rennie et al.'s reward)
    temperature: float = 1.0
    max_len: int = MAX_LEN
    seed: int = 0
    listener: str | None = None      # the reward listener's checkpoint (train split only)
    baseline: str = "greedy"         # "greedy" (Rennie et al.) | "mean": the mean reward of the other samples

    def __post_init__(self) -> None:
        if self.baseline not in ("greedy", "mean") or (self.baseline == "mean" and self.samples < 2):
            raise UserError(f"--baseline {self.baseline!r}: must be 'greedy' or 'mean' (the latter needs --samples "
                            f">= 2, got {self.samples})")
        for option, value, low in (("--samples", self.samples, 1), ("--epochs", self.epochs, 0),
                                   ("batch_size", self.batch_size, 1)):
            if value < low:
                raise UserError(f"{option} {value}: must be >= {low}")
        if not self.lr > 0 or self.lr == float("inf"):
            raise UserError(f"--lr {self.lr}: must be a finite number > 0")
        if self.listener_weight < 0 or (self.listener_weight > 0 and not self.listener):
            raise UserError(f"--listener-weight {self.listener_weight}: must be >= 0, and > 0 needs a reward "
                            f"listener (--listener)")


def repeat_rows(batch: FeatureBatch, k: int) -> FeatureBatch:
    """Each row of ``batch`` k times in a row: (B, ...) → (B·k, ...)."""
    index = torch.arange(batch.batch_size, device=batch.region_feats.device).repeat_interleave(k)
    return batch.index_select(index)


def sequence_logprob(model: CaptionModel, batch: FeatureBatch, tokens: Tensor) -> Tensor:
    """Σ_t log p(w_t | w_<t, x) of sentences ``tokens`` (N, T) (the tokens after BOS, EOS included, PAD after)
    for the N rows of ``batch``, with gradient → (N,)."""
    bos = torch.full_like(tokens[:, :1], BOS_ID)
    logits = model(batch, torch.cat([bos, tokens[:, :-1]], dim=1)).logits            # (N, T, V)
    logp = F.log_softmax(logits.float(), dim=-1).gather(-1, tokens[..., None])[..., 0]  # (N, T)
    return (logp * (tokens != PAD_ID)).sum(dim=1)


def scst_loss(logprob: Tensor, reward: Tensor, baseline: Tensor) -> Tensor:
    """The self-critical loss: logprob, reward (B, K), baseline (B,) (the greedy sentence's reward) or (B, K)
    (one per sample) → scalar."""
    if baseline.dim() == 1:
        baseline = baseline[:, None]
    advantage = (reward - baseline).detach()                                           # (B, K)
    return -(advantage * logprob).mean()


def listener_target_prob(listener: Any, sentences: Sequence[str], queries: Sequence[Query], store: Any,
                         vocab: Vocabulary) -> Tensor:
    """p_listener(target | sentence, scene) of each sentence → (N,): the softmax over the scene's objects."""
    examples = [ListenerExample(q.image_file, q.target, q.dest, s) for q, s in zip(queries, sentences)]
    batch = collate(examples, store, vocab)
    with torch.no_grad():
        target_logits, _ = listener(*listener_inputs(batch))                          # (N, n_objects)
    return torch.softmax(target_logits, dim=-1).gather(1, batch["target"][:, None])[:, 0]


class ScstReward:
    """r(w) = CIDEr-D(w; the object's references) + λ · p_listener(target | w) (module docstring).
    ``references`` must hold every object scored (train for the steps, valid for the selection); the document
    frequencies are the ``cider``'s own (the train split's)."""

    def __init__(self, cider: CiderReward, references: Mapping[str, Sequence[str]], listener: Any = None,
                 store: Any = None, vocab: Vocabulary | None = None, weight: float = 0.0) -> None:
        if weight > 0 and (listener is None or store is None or vocab is None):
            raise ValueError("ScstReward: a listener weight needs the listener, the feature store and the vocabulary")
        self.cider, self.weight = cider, weight
        self.references = {k: [tokenize(r) for r in refs] for k, refs in references.items()}
        self.listener, self.store, self.vocab = listener, store, vocab

    def __call__(self, keys: Sequence[str], queries: Sequence[Query], sentences: Sequence[str]) -> Tensor:
        """One sentence per (key, query) → rewards (N,)."""
        missing = [k for k in keys if k not in self.references]
        if missing:
            raise KeyError(f"ScstReward: no references for {missing[:5]}")
        reward = torch.tensor(self.cider.scores([tokenize(s) for s in sentences],
                                                [self.references[k] for k in keys]), dtype=torch.float32)
        if self.weight > 0:
            reward = reward + self.weight * listener_target_prob(self.listener, sentences, queries, self.store,
                                                                 self.vocab)
        return reward


def leave_one_out_baseline(reward: Tensor) -> Tensor:
    """(B, K) → (B, K): for each sample, the mean reward of the object's other K − 1 samples (the baseline of
    Luo 2020, "A better variant of self-critical sequence training"; zero-mean advantages per object)."""
    k = reward.shape[1]
    return (reward.sum(dim=1, keepdim=True) - reward) / (k - 1)


def scst_step(model: CaptionModel, batch: FeatureBatch, keys: Sequence[str], queries: Sequence[Query],
              vocab: Vocabulary, reward: ScstReward, cfg: ScstConfig, generator: torch.Generator
              ) -> tuple[Tensor, dict[str, float]]:
    """One step's loss for B objects, and its record: mean sample reward, mean greedy reward."""
    b, k = batch.batch_size, cfg.samples
    samples = sample_decode(model, batch, cfg.max_len, top_p=1.0, num=k, generator=generator,
                            temperature=cfg.temperature).flatten(0, 1)                  # (B·K, T)
    greedy = greedy_decode(model, batch, cfg.max_len)                                  # (B, T')
    model.train()
    sample_text = [vocab.decode(row) for row in samples.tolist()]
    greedy_text = [vocab.decode(row) for row in greedy.tolist()]
    rep_keys = [key for key in keys for _ in range(k)]
    rep_queries = [q for q in queries for _ in range(k)]
    r_sample = reward(rep_keys, rep_queries, sample_text).view(b, k)                   # (B, K)
    r_greedy = reward(keys, queries, greedy_text)                                      # (B,)
    logprob = sequence_logprob(model, repeat_rows(batch, k), samples).view(b, k)       # (B, K)
    baseline = r_greedy if cfg.baseline == "greedy" else leave_one_out_baseline(r_sample)
    loss = scst_loss(logprob, r_sample.to(logprob.device), baseline.to(logprob.device))
    return loss, {"reward_sample": float(r_sample.mean()), "reward_greedy": float(r_greedy.mean())}


# ---------------------------------------------------------------------------------------------------- the loop
def object_batches(scenes: Sequence[Any], batch_size: int, generator: torch.Generator
                   ) -> list[tuple[list[Any], list[Query]]]:
    """The scenes' (image, object) queries (:func:`crt_core.training.validation.queries_of`) shuffled by
    ``generator`` and cut into batches of (samples, queries)."""
    samples, queries = queries_of(scenes)
    order = torch.randperm(len(samples), generator=generator).tolist()
    return [([samples[i] for i in chunk], [queries[i] for i in chunk])
            for chunk in (order[start: start + batch_size] for start in range(0, len(order), batch_size))]


@stage(VALIDATION)
def valid_reward(model: CaptionModel, data: Any, reward: ScstReward, cfg: ScstConfig, device: torch.device,
                 batch_size: int = 64) -> dict[str, float]:
    """The mean reward of the greedy sentences of the valid split: SCST's selection metric (the objective itself,
    never the identification checker)."""
    if not data.valid:
        raise ValueError("scst: the valid split is empty; the selection needs it")
    total, n = 0.0, 0
    for samples, queries in object_batches(data.valid, batch_size, torch.Generator().manual_seed(0)):
        batch = data.store.batch(samples).to(device)
        greedy = greedy_decode(model, batch, cfg.max_len)
        r = reward([s.ref_key for s in samples], queries, [data.vocab.decode(row) for row in greedy.tolist()])
        total, n = total + float(r.sum()), n + len(samples)
    return {"valid_reward": total / max(n, 1)}


def scst_train(model: CaptionModel, data: Any, cfg: ScstConfig, reward: ScstReward, device: torch.device,
               last_path: Any = None, run_config: Mapping[str, Any] | None = None, progress: bool = False
               ) -> dict[str, Any]:
    """``cfg.epochs`` epochs of SCST over the train objects. After each epoch the valid reward is measured and,
    with ``last_path``, the model, optimizer, curve and RNG are saved there (with ``run_config``, the run's profile
    as a dict, as every checkpoint carries), so a stopped run resumes at the next epoch. Returns {"curve": [{epoch, steps, reward_sample, reward_greedy, valid_reward}], "best_state",
    "best_epoch"}; the best epoch is the one with the highest valid reward (epoch 0: the cross-entropy model)."""
    optimizer = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    generator = torch.Generator().manual_seed(cfg.seed)
    curve = [{"epoch": 0, "steps": 0, **valid_reward(model, data, reward, cfg, device)}]
    best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
    start = 1
    if last_path is not None and Path(last_path).is_file():
        last = load_checkpoint(last_path)
        model.load_state_dict(last["model"])
        optimizer.load_state_dict(last["optimizer"])
        generator.set_state(last["generator"])
        curve, best_state, start = last["curve"], last["best_state"], last["epoch"] + 1
    steps = curve[-1]["steps"]
    for epoch in range(start, cfg.epochs + 1):
        model.train()
        records = []
        batches = object_batches(data.train, cfg.batch_size, generator)
        for k, (samples, queries) in enumerate(batches, 1):
            with stage(SCST_STEPS):
                batch = data.store.batch(samples).to(device)
                loss, record = scst_step(model, batch, [s.ref_key for s in samples], queries, data.vocab, reward,
                                         cfg, generator)
                optimizer.zero_grad(set_to_none=True)
                loss.backward()
                optimizer.step()
            records.append(record)
            steps += 1
            if progress and (k % 20 == 0 or k == len(batches)):
                print(f"scst epoch {epoch}/{cfg.epochs} step {k}/{len(batches)}: sample reward "
                      f"{record['reward_sample']:.3f}, greedy {record['reward_greedy']:.3f}", flush=True)
        point = {"epoch": epoch, "steps": steps,
                 **{key: sum(r[key] for r in records) / len(records) for key in ("reward_sample", "reward_greedy")},
                 **valid_reward(model, data, reward, cfg, device)}
        if point["valid_reward"] > max(c["valid_reward"] for c in curve):
            best_state = {k: v.detach().clone() for k, v in model.state_dict().items()}
        curve.append(point)
        if last_path is not None:
            save_checkpoint(last_path, {"config": dict(run_config or {}), "model": model.state_dict(), "optimizer": optimizer.state_dict(),
                                        "generator": generator.get_state(), "curve": curve,
                                        "best_state": best_state, "epoch": epoch})
    best_epoch = max(curve, key=lambda c: c["valid_reward"])["epoch"]
    return {"curve": curve, "best_state": best_state, "best_epoch": best_epoch}
