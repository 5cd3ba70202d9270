"""The augmentation study of notebook 07: does adding CRT-generated instructions (``crt augment``) to the training
data help a listener pick the target? Listeners are trained per seed on train alone and on train + augmented
data and compared on the test references.
"""
from __future__ import annotations

import dataclasses
import multiprocessing
import time
import warnings
from concurrent.futures import ProcessPoolExecutor
from pathlib import Path
from typing import Any, Sequence

import numpy as np
import pandas as pd
from scipy import stats

from crt_core.features.listener_batch import examples_from_scenes
from crt_core.models.listener import ListenerConfig
from crt_core.training.listener import examples_from_augmented, listener_accuracy, train_listener

# Sizes of the augmentation study per profile (notebook 07). ``max_images``: train images augmented (None = all);
# ``num``: sentences sampled per (object, destination); ``rerank_samples``: nucleus samples added to the K beams
# of the reranked export (the best ``num`` by the reranking score are kept); ``workers``: listeners trained at once. Chosen so smoke runs in about a minute and default in
# about 5 minutes on 2 cores (an estimate; the CRT run itself comes from the main grid).
AUGMENTATION_STUDY: dict[str, dict[str, Any]] = {
    "smoke": {"seeds": (0, 1), "num": 2, "top_p": 0.9, "max_images": None, "listener_epochs": 6,
              "rerank_samples": 2, "workers": 2},
    "default": {"seeds": (0, 1, 2), "num": 2, "top_p": 0.9, "max_images": 40, "listener_epochs": 3,
                "rerank_samples": 4, "workers": 2},
    "paper": {"seeds": (0, 1, 2, 3, 4), "num": 5, "top_p": 0.9, "max_images": None, "listener_epochs": 10,
              "rerank_samples": 8, "workers": 2},
}


def study_settings(profile_name: str) -> dict[str, Any]:
    """The augmentation study's sizes for a profile, with the listener config they imply."""
    if profile_name not in AUGMENTATION_STUDY:
        raise ValueError(f"no augmentation study settings for profile {profile_name!r}; "
                         f"choose one of {sorted(AUGMENTATION_STUDY)}")
    out = dict(AUGMENTATION_STUDY[profile_name])
    out["listener"] = ListenerConfig(epochs=out["listener_epochs"])
    return out


PLAIN_ARM = "train + CRT-augmented"
_FORKED: dict[str, Any] = {}          # what forked workers of :func:`augmentation_experiment` read (no pickling)


def _train_and_score(job: tuple[str, int]) -> dict[str, Any]:
    """One listener of the study: arm ``name`` trained with ``seed``, scored on the test references."""
    name, seed = job
    data, arms, test, cfg, progress = (_FORKED[k] for k in ("data", "arms", "test", "cfg", "progress"))
    t0 = time.perf_counter()
    listener, _ = train_listener(arms[name], data.store, data.vocab, dataclasses.replace(cfg, seed=seed),
                                 progress=progress)
    acc = listener_accuracy(listener, test, data.store, data.vocab)
    return {"training set": name, "seed": seed, "train_examples": len(arms[name]),
            "test target accuracy": acc["target_accuracy"], "test dest accuracy": acc["dest_accuracy"],
            "test both accuracy": acc["both_accuracy"], "seconds": round(time.perf_counter() - t0, 2)}


def augmentation_experiment(data: Any, augmented_dir: str | Path | dict[str, str | Path],
                            seeds: Sequence[int] = (0, 1, 2), cfg: ListenerConfig | None = None,
                            progress: bool = False, workers: int = 1) -> Any:
    """Does CRT augmentation help a listener? Per seed, train on the train split's references alone and on
    those plus each augmented export of the train images (``augmented_dir``: one folder, the arm
    "train + CRT-augmented", or {arm name: folder}); score every listener on the test references.
    Returns one row per (training set, seed).

    ``workers`` > 1 trains that many listeners at once in forked processes (they inherit the feature store
    instead of pickling it). Every listener seeds itself and trains with ``cfg.num_threads`` threads, so the rows
    do not depend on ``workers`` (tested), only ``seconds`` does."""
    cfg = cfg or ListenerConfig()
    folders = augmented_dir if isinstance(augmented_dir, dict) else {PLAIN_ARM: augmented_dir}
    base = examples_from_scenes(data.train)
    train_images = {s.image_file for s in data.train}
    arms = {"train": base, **{name: base + examples_from_augmented(folder, images=train_images)
                              for name, folder in folders.items()}}
    _FORKED.update(data=data, arms=arms, test=examples_from_scenes(data.test), cfg=cfg, progress=progress)
    jobs = [(name, seed) for seed in seeds for name in arms]
    try:
        if workers > 1 and len(jobs) > 1:
            with ProcessPoolExecutor(max_workers=min(workers, len(jobs)),
                                     mp_context=multiprocessing.get_context("fork")) as pool:
                rows = list(pool.map(_train_and_score, jobs))
        else:
            rows = [_train_and_score(job) for job in jobs]
    finally:
        _FORKED.clear()
    return pd.DataFrame(rows)


def summarise_augmentation(df: Any) -> Any:
    """Mean ± std (ddof 1) over seeds per training set."""
    cols = ["test target accuracy", "test dest accuracy", "test both accuracy"]
    g = df.groupby("training set", sort=False)
    out = g[cols].agg(["mean", "std"])
    out.columns = [f"{a} {b}" for a, b in out.columns]
    out.insert(0, "seeds", g.size())
    out.insert(1, "train_examples", g["train_examples"].first())
    return out.reset_index()


def augmentation_effect(df: Any, arm: str | None = None, against: str = "train") -> dict[str, Any]:
    """Mean difference (``arm`` − ``against``; default the one augmented arm − train only) of the test
    accuracies over seeds, with a **paired** t-test (``scipy.stats.ttest_rel``) and the Wilcoxon signed-rank
    p-value over the seeds both arms share: each seed is one listener initialisation and data order trained on
    both sets, so the comparison is within seed. The p-values are NaN with fewer than 2 shared seeds, or when
    every paired difference is 0."""

    if arm is None:
        others = [a for a in dict.fromkeys(df["training set"]) if a != against]
        if len(others) != 1:
            raise ValueError(f"augmentation_effect: name the arm to compare with {against!r}, one of {others}")
        arm = others[0]
    base = df[df["training set"] == against].set_index("seed")
    aug = df[df["training set"] == arm].set_index("seed")
    shared = sorted(set(base.index) & set(aug.index))
    out: dict[str, Any] = {"arm": arm, "against": against, "paired seeds": float(len(shared))}
    for col in ("test target accuracy", "test dest accuracy"):
        a, b = aug.loc[shared, col].to_numpy(float), base.loc[shared, col].to_numpy(float)
        d = a - b
        out[f"{col} difference"] = float(d.mean()) if len(d) else float("nan")
        out[f"{col} difference std"] = float(d.std(ddof=1)) if len(d) > 1 else float("nan")
        testable = len(d) > 1 and bool(np.any(d != 0))
        with warnings.catch_warnings():   # scipy warns on tiny samples; the p-value stands
            warnings.simplefilter("ignore")
            out[f"{col} p"] = float(stats.ttest_rel(a, b).pvalue) if testable else float("nan")
            out[f"{col} wilcoxon p"] = float(stats.wilcoxon(d).pvalue) if testable else float("nan")
    return out


def listener_report_table(report: dict[str, Any]) -> Any:
    """The listener's accuracies (×100) on train, valid, the test references (the human instructions: a reference
    point, not a ceiling; :mod:`crt_core.experiments.listener_runs`) and chance."""
    rows = {"train": report["train"], "valid": report["valid"], "test references (human instructions)":
            report["test_references"], "test chance": {"n": report["test_references"]["n"],
                                                       **report["chance_test"]}}
    return pd.DataFrame(rows).T[["n", "target_accuracy", "dest_accuracy", "both_accuracy"]]
