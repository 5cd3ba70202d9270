"""No committed artefact a user reads names a path of the machine it was made on: the results, the tables, the
shipped model, the notebooks and the README hold paths relative to the repository only."""
import re
import subprocess
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SHIPPED = ("results", "paper_tables", "models", "notebooks", "README.md")
MACHINE_PATH = re.compile(r"(?<![\w.<])/(?:work|tmp|root|home|Users|var/folders)/")


def machine_paths(text: str) -> list[str]:
    """The machine paths in ``text`` (an absolute path under /work, /tmp, /root, /home, /Users, /var/folders)."""
    return [text[max(0, m.start() - 20): m.end() + 30] for m in MACHINE_PATH.finditer(text)]


def test_the_pattern_finds_machine_paths_and_leaves_relative_ones():
    assert machine_paths('"run": "/tmp/exp/default_crt_g_s0"') and machine_paths("cd /work/main && make")
    assert not machine_paths('"run_dir": "results/runs/default_crt_g_s0"') and not machine_paths("<scratch>/x.pt")
    assert not machine_paths("see docs/decisions.md and https://example.org/work/x")


def test_no_committed_artefact_names_a_machine_path():
    try:
        files = subprocess.run(["git", "ls-files", "--", *SHIPPED], cwd=REPO, capture_output=True, text=True,
                               check=True).stdout.splitlines()
    except (OSError, subprocess.CalledProcessError):
        pytest.skip("not a git checkout")
    found = []
    for name in files:
        path = REPO / name
        if not path.is_file() or path.suffix in (".png", ".pt", ".jpg", ".pdf", ".crtfeat", ".npz"):
            continue
        try:
            text = path.read_text(encoding="utf-8")
        except (UnicodeDecodeError, OSError):
            continue
        found += [f"{name}: ...{hit}..." for hit in machine_paths(text)]
    assert not found, "machine paths in committed artefacts:\n" + "\n".join(found[:20])
