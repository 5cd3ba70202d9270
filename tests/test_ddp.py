"""DDP: two CPU processes (gloo) launched by torch.distributed.run train the tiny job and stay in sync."""
from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import torch

from crt_core.training.checkpoint import load_checkpoint, seed_everything
from crt_core.models import build_model
from crt_core.training import profile_from_dict


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_gloo_ranks_end_with_identical_weights(tmp_path):
    run_dir, dump = tmp_path / "run", tmp_path / "weights"
    cmd = [sys.executable, "-m", "torch.distributed.run", "--nnodes", "1", "--nproc-per-node", "2",
           "--master-addr", "127.0.0.1", "--master-port", str(_free_port()),
           "-m", "crt_core.training.tiny", "--tiny-test", str(run_dir), "--epochs", "2", "--checkpoint-every", "4",
           "--dump-weights", str(dump)]
    env = {**os.environ, "OMP_NUM_THREADS": "1", "GLOO_SOCKET_IFNAME": "lo"}
    proc = subprocess.run(cmd, env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]

    w0, w1 = torch.load(dump / "rank0.pt"), torch.load(dump / "rank1.pt")
    assert w0.keys() == w1.keys() and w0
    for k in w0:
        assert torch.equal(w0[k], w1[k]), f"ranks disagree on {k}"

    # 48 samples, global batch 2 × 4 = 8 → 6 steps per epoch; rank 0 wrote the checkpoint and the summary
    summary = json.loads((run_dir / "summary.json").read_text())
    assert summary["world_size"] == 2 and summary["steps"] == 12 and summary["samples_seen"] == 96
    last = load_checkpoint(run_dir / "last.pt")
    assert len(last["rng"]) == 2 and last["finished"]
    for k in w0:
        assert torch.equal(last["model"][k], w0[k])
    # the weights trained: they differ from the initial weights of the same seed
    seed_everything(0)
    initial = build_model(profile_from_dict(last["config"]).model).state_dict()
    assert any(not torch.equal(w0[k], initial[k]) for k in w0)
    # validation ran on rank 0 only, every 16 global samples (16, 32, ..., 96 = the end)
    valid = [json.loads(line) for line in (run_dir / "curves" / "valid.jsonl").read_text().splitlines()]
    assert [r["samples"] for r in valid] == [16, 32, 48, 64, 80, 96]
