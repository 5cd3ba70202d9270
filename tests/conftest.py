"""Shared fixtures: one smoke-profile synthetic dataset per test session (seconds to generate)."""
import os
from pathlib import Path

import pytest
import torch

REPO = Path(__file__).resolve().parents[1]
SHARED_REFERENCE = REPO.parent / "shared" / "reference"


def pytest_configure(config):
    """Under pytest-xdist (``make test`` runs ``-n auto``) every worker is one process per core: one torch
    thread each, so that workers do not contend for the cores (two threads on one core are many times slower)."""
    if os.environ.get("PYTEST_XDIST_WORKER"):
        torch.set_num_threads(1)
    elif getattr(config.option, "numprocesses", None):
        # the controller, before any worker starts: the project's smoke dataset (data/synthetic-smoke), which
        # tests in several files use, is generated once here instead of by two workers at the same time
        from crt_core.config import get_profile
        from crt_core.data.prepare import ensure_dataset

        ensure_dataset(get_profile("smoke").data, progress=False)


def cpu_signature() -> dict:
    """What bit-for-bit float results depend on: the torch build and the CPU's vector capability (AVX2, AVX512,
    ...): matmul kernels differ between them, so exact values pinned on one need not hold on another."""
    return {"torch": torch.__version__, "cpu_capability": torch.backends.cpu.get_cpu_capability()}


def skip_unless_pinned_here(golden: dict) -> None:
    """Skip the exact-value checks of a golden file pinned on another kind of machine (its ``machine`` key)."""
    if golden.get("machine") != cpu_signature():
        pytest.skip(f"exact values pinned on {golden.get('machine')}; this machine is {cpu_signature()} (float "
                    f"results differ across CPU kinds; rewrite the golden file here only before a change that must "
                    f"keep outputs)")


@pytest.fixture(scope="session")
def smoke_dataset(tmp_path_factory) -> Path:
    from crt_core.config import get_profile
    from crt_core.data.synth import generate_dataset

    out = tmp_path_factory.mktemp("synthetic-smoke")
    generate_dataset(out, get_profile("smoke").data, seed=0, progress=False)
    return out


@pytest.fixture(scope="session")
def reference_image() -> Path:
    path = SHARED_REFERENCE / "pfn-pic-example-scene.png"
    if not path.is_file():
        pytest.skip("../shared/reference is not present (developers and CI only)")
    return path


@pytest.fixture(scope="module")
def one_torch_thread():
    """One torch thread for a module: on the shared 2-core machine two contending threads are many times slower
    (results are the same)."""
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def trained_smoke_run(tmp_path_factory, smoke_dataset) -> Path:
    """A smoke CRT run trained once per test session (shared through the session's base temp folder)."""
    from crt_core.config import get_profile
    from crt_core.training import TrainOptions, prepare_run_data, train_run

    base = tmp_path_factory.getbasetemp()
    run_dir = base / "crt-smoke-run"
    if not (run_dir / "summary.json").is_file():
        profile = get_profile("smoke")
        profile.data.data_root = str(smoke_dataset)
        profile.features.cache_dir = str(base / "crt-features")
        profile.train.epochs = {**profile.train.epochs, "crt": 8}   # enough to name a bin most of the time
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            data = prepare_run_data(profile)
            train_run(profile, "crt", None, 0, run_dir, data=data, options=TrainOptions(progress=False, device="cpu"))
        finally:
            torch.set_num_threads(threads)
    return run_dir


@pytest.fixture(scope="session")
def smoke_crt_run(tmp_path_factory, smoke_dataset) -> Path:
    return trained_smoke_run(tmp_path_factory, smoke_dataset)
