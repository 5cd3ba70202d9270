"""Fault injection (issue 16): a user's data is never written, a checkpoint never runs code, Java cannot hang
the tool, one run folder has one writer, and every user error is one line with exit 2 (environment: exit 3)."""
from __future__ import annotations

import hashlib
import json
import os
import shutil
import socket
import subprocess
import sys
from pathlib import Path

import pytest
import torch


REPO = Path(__file__).resolve().parents[1]
MINI = REPO / "tests" / "fixtures" / "pfnpic_mini"


def tree_hashes(folder: Path) -> dict[str, str]:
    return {str(p.relative_to(folder)): hashlib.sha256(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


def run_crt(args: list[str], env: dict | None = None, cwd: Path | None = None) -> subprocess.CompletedProcess:
    full_env = {**os.environ, "OMP_NUM_THREADS": "1", **(env or {})}
    return subprocess.run([sys.executable, "-m", "crt_core.cli", *args], capture_output=True, text=True,
                          env=full_env, cwd=cwd or REPO, timeout=300)


@pytest.fixture()
def real_format_copy(tmp_path: Path) -> Path:
    """pfnpic_mini with its images drawn (a real-format folder: no synthetic marker)."""
    from PIL import Image

    data = tmp_path / "pfnpic"
    shutil.copytree(MINI, data)
    (data / "image_file").mkdir()
    for name, size in (("1.png", (1280, 960)), ("2.png", (640, 480)), ("3.png", (640, 480)), ("4.png", (640, 480))):
        Image.new("RGB", size, (120, 130, 140)).save(data / "image_file" / name)
    return data


# ---------------------------------------------------------------------------------------------- 1. user data
@pytest.mark.parametrize("read_only", [False, True])
def test_train_with_default_source_leaves_a_real_dataset_byte_identical(real_format_copy, tmp_path, read_only):
    before = tree_hashes(real_format_copy)
    if read_only:
        for p in [real_format_copy, *real_format_copy.rglob("*")]:
            p.chmod(0o555 if p.is_dir() else 0o444)
    try:
        proc = run_crt(["train", "--profile", "smoke", "--set", f"data.data_root={real_format_copy}",
                        "--set", f"features.cache_dir={tmp_path / 'cache' / 'features'}",
                        "--run-dir", str(tmp_path / "run"), "--quiet"])
    finally:
        for p in [real_format_copy, *real_format_copy.rglob("*")]:
            p.chmod(0o755 if p.is_dir() else 0o644)
    assert proc.returncode == 2, proc.stderr
    assert "Traceback" not in proc.stderr
    assert "data.source=pfnpic" in proc.stderr and str(real_format_copy) in proc.stderr
    assert tree_hashes(real_format_copy) == before


def test_synth_refuses_a_folder_it_did_not_make_and_regenerates_its_own(tmp_path, real_format_copy):
    """Never into someone's data; into its own folder only with the same settings, or to finish a half-made one."""
    from crt_core.config import get_profile
    from crt_core.data.ownership import MARKER, NotOurFolder
    from crt_core.data.synth import generate_dataset

    cfg = get_profile("smoke").data
    cfg.train_images, cfg.test_images = 2, 1
    before = tree_hashes(real_format_copy)
    with pytest.raises(NotOurFolder, match="did not make"):
        generate_dataset(real_format_copy, cfg, seed=0, progress=False)
    assert tree_hashes(real_format_copy) == before
    ours = tmp_path / "ours"
    generate_dataset(ours, cfg, seed=0, progress=False)
    assert (ours / MARKER).is_file()
    generate_dataset(ours, cfg, seed=0, progress=False)       # ours, same settings: rewritten (the same bytes)
    with pytest.raises(NotOurFolder, match="seed: 0 there, 1 asked"):
        generate_dataset(ours, cfg, seed=1, progress=False)   # other settings: runs point at it, never regenerated
    (ours / "synthetic_config.json").unlink()                  # as a generation killed half-way leaves it
    generate_dataset(ours, cfg, seed=1, progress=False)


def test_splits_are_written_under_the_cache_not_into_the_dataset(smoke_dataset, tmp_path_factory):
    from crt_core.config import get_profile
    from crt_core.data.prepare import ensure_dataset
    from crt_core.training import prepare_run_data

    profile = get_profile("smoke")
    profile.data.data_root = str(smoke_dataset)
    profile.features.cache_dir = str(tmp_path_factory.getbasetemp() / "crt-features")   # shared with conftest
    ensure_dataset(profile.data, progress=False)            # stamps the (generator-made) folder once
    before = tree_hashes(smoke_dataset)
    prepare_run_data(profile)
    assert not (smoke_dataset / "splits").exists()
    assert tree_hashes(smoke_dataset) == before
    assert list((tmp_path_factory.getbasetemp() / "splits").glob("*/seed0/manifest.json"))


def test_missing_real_data_message_names_the_real_path(tmp_path):
    proc = run_crt(["train", "--profile", "smoke", "--set", "data.source=pfnpic",
                    "--set", f"data.data_root={tmp_path / 'nowhere'}", "--run-dir", str(tmp_path / "r")])
    assert proc.returncode == 2
    assert "{root}" not in proc.stderr and f"--out {tmp_path / 'nowhere'}" in proc.stderr


# ------------------------------------------------------------------------------------------ 2. checkpoints
class _Payload:
    def __init__(self, marker: Path) -> None:
        self.marker = marker

    def __reduce__(self):
        return (os.system, (f"touch {self.marker}",))


def _malicious_checkpoint(tmp_path: Path) -> tuple[Path, Path]:
    marker = tmp_path / "pwned"
    path = tmp_path / "evil.pt"
    torch.save({"format": "crt_core.training.checkpoint/1", "config": {}, "model": _Payload(marker)}, path)
    return path, marker


def test_malicious_checkpoint_runs_nothing_through_load_checkpoint(tmp_path):
    from crt_core.training.checkpoint import CheckpointError, load_checkpoint

    path, marker = _malicious_checkpoint(tmp_path)
    with pytest.raises(CheckpointError, match="Nothing in it was run"):
        load_checkpoint(path)
    assert not marker.exists()


def test_malicious_checkpoint_runs_nothing_through_crt_generate(tmp_path):
    path, marker = _malicious_checkpoint(tmp_path)
    image = tmp_path / "img.png"
    from PIL import Image

    Image.new("RGB", (64, 64)).save(image)
    proc = run_crt(["generate", "--checkpoint", str(path), "--image", str(image), "--target", "1,1,10,10",
                    "--dest", "tl"])
    assert proc.returncode == 2, proc.stderr
    assert str(path) in proc.stderr and "Traceback" not in proc.stderr
    assert not marker.exists()


def test_checkpoint_round_trip_is_weights_only(tmp_path):
    import numpy as np

    from crt_core.training.checkpoint import capture_rng_states, load_checkpoint, restore_rng_states, save_checkpoint

    np.random.seed(5)
    states = capture_rng_states()
    expected = np.random.rand(3)
    save_checkpoint(tmp_path / "c.pt", {"config": {"betas": (0.9, 0.99), "root": tmp_path},
                                         "model": {"w": torch.ones(2)}, "rng": [states]})
    torch.load(tmp_path / "c.pt", weights_only=True)            # loads under the restricted unpickler
    ckpt = load_checkpoint(tmp_path / "c.pt")
    restore_rng_states(ckpt["rng"][0])
    assert np.allclose(np.random.rand(3), expected)
    assert ckpt["config"]["root"] == str(tmp_path)


def test_every_torch_load_in_the_package_is_weights_only():
    for path in (REPO / "crt_core").rglob("*.py"):
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1):
            if "torch.load(" in line and not line.lstrip().startswith(("#", "``")):
                assert "weights_only=True" in line, f"{path}:{n}: {line.strip()}"


# ------------------------------------------------------------------------------------------------ 3. Java
def _fake_java(tmp_path: Path, body: str) -> Path:
    bin_dir = tmp_path / "bin"
    bin_dir.mkdir(exist_ok=True)
    java = bin_dir / "java"
    java.write_text(f"#!/bin/sh\n{body}\n")
    java.chmod(0o755)
    return java


def test_hung_ptb_tokenizer_is_killed_with_a_clear_error(tmp_path, monkeypatch):
    from crt_core.errors import JavaError
    from crt_core.evaluation.java import ptb_tokenize

    java = _fake_java(tmp_path, "exec sleep 60")
    monkeypatch.setenv("CRT_JAVA_TIMEOUT", "1")
    with pytest.raises(JavaError, match="PTBTokenizer.*within 1 s.*CRT_JAVA_TIMEOUT"):
        ptb_tokenize(["a red cup"], java=str(java))


def test_hung_meteor_is_killed_with_a_clear_error(tmp_path, monkeypatch):
    from crt_core.errors import JavaError
    from crt_core.evaluation.java import Meteor

    java = _fake_java(tmp_path, "exec sleep 60")
    monkeypatch.setenv("CRT_JAVA_TIMEOUT", "1")
    meteor = Meteor(java=str(java))
    with pytest.raises(JavaError, match="METEOR.*within 1 s"):
        meteor.score(["a cup"], [["a red cup"]])
    meteor.close()


def test_java_missing_or_hung_through_the_cli_exits_3_without_traceback(smoke_crt_run, tmp_path):
    no_java = tmp_path / "empty-bin"
    no_java.mkdir()
    env_missing = {"PATH": f"{no_java}"}
    proc = subprocess.run([sys.executable, "-m", "crt_core.cli", "evaluate", str(smoke_crt_run),
                           "--split", "valid", "--checkpoint", "best.pt"], capture_output=True, text=True,
                          env={**os.environ, **env_missing, "OMP_NUM_THREADS": "1"}, cwd=REPO, timeout=300)
    assert proc.returncode == 3, proc.stderr
    assert "not found on PATH" in proc.stderr and "Traceback" not in proc.stderr
    _fake_java(tmp_path, "exec sleep 60")
    proc = run_crt(["evaluate", str(smoke_crt_run), "--split", "valid", "--out", str(tmp_path / "m.json")],
                   env={"PATH": f"{tmp_path / 'bin'}:{os.environ['PATH']}", "CRT_JAVA_TIMEOUT": "2"})
    assert proc.returncode == 3, proc.stderr
    assert "PTBTokenizer" in proc.stderr and "CRT_JAVA_TIMEOUT" in proc.stderr and "Traceback" not in proc.stderr


# ------------------------------------------------------------------------------------------------ 4. lock
def test_second_train_into_a_locked_run_folder_refuses_with_exit_2(smoke_dataset, tmp_path):
    run_dir = tmp_path / "run"
    holder = subprocess.Popen([sys.executable, "-c",
                               "import sys, time; from crt_core.training.runlock import acquire; acquire(sys.argv[1]); "
                               "print('locked', flush=True); time.sleep(120)", str(run_dir)],
                              stdout=subprocess.PIPE, text=True, cwd=REPO)
    try:
        assert holder.stdout.readline().strip() == "locked"
        proc = run_crt(["train", "--profile", "smoke", "--set", f"data.data_root={smoke_dataset}",
                        "--run-dir", str(run_dir), "--quiet"])
        assert proc.returncode == 2, proc.stderr
        assert f"pid {holder.pid}" in proc.stderr and "Traceback" not in proc.stderr
        assert not (run_dir / "config.json").exists()
    finally:
        holder.kill()
        holder.wait()


def test_stale_lock_of_a_dead_process_is_taken_over(tmp_path):
    from crt_core.training.runlock import LOCK_NAME, acquire, release

    dead = subprocess.Popen([sys.executable, "-c", "pass"])
    dead.wait()
    (tmp_path / LOCK_NAME).write_text(json.dumps({"pid": dead.pid, "host": socket.gethostname(), "since": "x"}))
    path = acquire(tmp_path)
    assert json.loads(path.read_text())["pid"] == os.getpid()
    release(path)
    assert not path.exists()


def test_grid_without_java_exits_3_before_training_anything(smoke_dataset, tmp_path):
    no_java = tmp_path / "empty-bin"
    no_java.mkdir()
    proc = subprocess.run([sys.executable, "-m", "crt_core.cli", "grid", "--profile", "smoke", "--method", "crt",
                           "--condition", "g", "--results", str(tmp_path / "runs"),
                           "--set", f"data.data_root={smoke_dataset}"], capture_output=True, text=True,
                          env={**os.environ, "PATH": str(no_java), "CRT_METEOR_SERVER": "0"}, cwd=REPO, timeout=300)
    assert proc.returncode == 3, proc.stderr
    assert "not found on PATH" in proc.stderr and not (tmp_path / "runs").exists()
