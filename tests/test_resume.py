"""Exact resume: a run killed with SIGKILL mid-run and restarted ends bit-identical to an uninterrupted run.

Both runs are real subprocesses of the tiny in-memory job (``python -m crt_core.training.tiny --tiny-test RUN``), so
the comparison covers everything a fresh process has to restore: weights, Adam moments, the schedule step, the
data order and position, and the python/numpy/torch RNG states (dropout is on in the tiny model).
"""
from __future__ import annotations

import dataclasses
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
import torch

from crt_core.training.checkpoint import CheckpointError, load_checkpoint
from crt_core.training import TrainOptions, train_run
from crt_core.training.tiny import tiny_job, tiny_score

EPOCHS = 3
TOTAL_STEPS = EPOCHS * 12      # tiny_job: 48 train samples, batch 4


def _cmd(run_dir: Path, *extra: str) -> list[str]:
    return [sys.executable, "-m", "crt_core.training.tiny", "--tiny-test", str(run_dir), "--epochs", str(EPOCHS),
            "--checkpoint-every", "3", *extra]


def _env() -> dict[str, str]:
    return {**os.environ, "OMP_NUM_THREADS": "1", "PYTHONHASHSEED": "0"}


def _checkpoint_step(path: Path) -> int | None:
    if not path.exists():
        return None
    try:
        return int(load_checkpoint(path)["run_state"]["step"])
    except CheckpointError:
        return None


def _assert_same_state(a: dict, b: dict) -> None:
    assert a.keys() == b.keys()
    for k in a:
        assert torch.equal(a[k], b[k]), f"tensor {k} differs"


def _assert_same_outcome(ref_dir: Path, run_dir: Path) -> None:
    ref_last, last = load_checkpoint(ref_dir / "last.pt"), load_checkpoint(run_dir / "last.pt")
    _assert_same_state(ref_last["model"], last["model"])
    _assert_same_state(load_checkpoint(ref_dir / "best.pt")["model"], load_checkpoint(run_dir / "best.pt")["model"])
    for key in ("step", "samples_seen", "best_value", "best_step", "loss_curve"):
        assert ref_last["run_state"][key] == last["run_state"][key], key
    strip = lambda curve: [{k: v for k, v in r.items() if k != "seconds"} for r in curve]   # noqa: E731
    assert strip(ref_last["run_state"]["valid_curve"]) == strip(last["run_state"]["valid_curve"])
    for state_a, state_b in zip(ref_last["optimizer"]["state"].values(), last["optimizer"]["state"].values()):
        _assert_same_state(state_a, state_b)
    ref_sum = json.loads((ref_dir / "summary.json").read_text())
    run_sum = json.loads((run_dir / "summary.json").read_text())
    for key in ("steps", "best_value", "best_step", "final_valid", "selection_metric"):
        assert ref_sum[key] == run_sum[key], key
    assert (ref_dir / "curves" / "loss.jsonl").read_text() == (run_dir / "curves" / "loss.jsonl").read_text()


def test_sigkill_mid_run_then_restart_is_bit_identical(tmp_path):
    ref_dir, run_dir = tmp_path / "uninterrupted", tmp_path / "killed"
    reference = subprocess.Popen(_cmd(ref_dir), env=_env(), stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    victim = subprocess.Popen(_cmd(run_dir, "--sleep-per-step", "0.25"), env=_env(), stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE)
    deadline = time.monotonic() + 60
    killed_at = None
    while time.monotonic() < deadline and victim.poll() is None:
        step = _checkpoint_step(run_dir / "last.pt")
        if step is not None and step >= 6:
            victim.send_signal(signal.SIGKILL)
            killed_at = step
            break
        time.sleep(0.05)
    victim.wait(timeout=30)
    assert killed_at is not None, f"the run ended or stalled before a mid-run checkpoint: {victim.stderr.read()}"
    assert victim.returncode == -signal.SIGKILL
    saved = load_checkpoint(run_dir / "last.pt")
    assert not saved["finished"] and 6 <= saved["run_state"]["step"] < TOTAL_STEPS
    assert not (run_dir / "summary.json").exists()

    restart = subprocess.run(_cmd(run_dir), env=_env(), capture_output=True, text=True, timeout=120)
    assert restart.returncode == 0, restart.stderr
    assert reference.wait(timeout=120) == 0, reference.stderr.read()
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["resumed_from_step"] == saved["run_state"]["step"] and summary["steps"] == TOTAL_STEPS
    _assert_same_outcome(ref_dir, run_dir)


def test_in_process_crash_at_every_kind_of_point_resumes_identically(tmp_path):
    """A crash right after a checkpoint, between checkpoints, and right after a validation: same end state."""
    torch.set_num_threads(1)
    profile, data = tiny_job(seed=0)
    profile.train.epochs = {m: 2 for m in profile.train.epochs}
    ref_dir = tmp_path / "ref"
    opts = TrainOptions(checkpoint_every=3, log_every=3, score_fn=tiny_score, progress=False)
    train_run(profile, "crt", None, 0, ref_dir, data, options=opts)

    class Crash(Exception):
        pass

    for crash_step in (6, 11, 12):   # 6: just checkpointed; 11: two steps after one; 12: epoch end + validation
        run_dir = tmp_path / f"crash{crash_step}"

        def hook(step, model, crash_step=crash_step):
            if step == crash_step:
                raise Crash

        with pytest.raises(Crash):
            train_run(profile, "crt", None, 0, run_dir, data, options=dataclasses.replace(opts, step_hook=hook))
        summary = train_run(profile, "crt", None, 0, run_dir, data, options=opts)
        assert summary["resumed_from_step"] == crash_step // 3 * 3
        _assert_same_outcome(ref_dir, run_dir)


def test_a_resume_mismatch_names_each_field_and_both_values():
    from crt_core.training.checkpoint import CheckpointError
    from crt_core.training.run_config import check_same_run, differing_fields

    saved = {"profile": {"train": {"schedule": "noam", "lr": 5e-4}, "name": "default"}, "seed": 0}
    now = {"profile": {"train": {"schedule": "constant", "lr": 5e-4}, "name": "smoke"}, "seed": 0, "extra": 1}
    assert differing_fields(saved, now) == [("extra", "<not set>", 1), ("profile.name", "default", "smoke"),
                                            ("profile.train.schedule", "noam", "constant")]
    with pytest.raises(CheckpointError, match=r"profile.train.schedule: checkpoint has 'noam', this run has "
                                              r"'constant'.*--restart"):
        check_same_run(Path("last.pt"), {"run_config": saved}, now)
