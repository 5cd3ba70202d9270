"""A user's folder is never lost, and nothing loads silently wrong.

Each test is one case a sweep of bad inputs found at f7fd112 (exit 0 there, and the folder overwritten or a wrong
result written): every command that writes refuses a folder it did not make, its own input and a folder of another
kind, with exit 2 naming the folder and the option; a checkpoint meets only the data it was trained on; a damaged
checkpoint or exported model is refused by the sha256 recorded beside it.
"""
from __future__ import annotations

import json
import shutil
from pathlib import Path

import pytest

from crt_core.cli.commands import main
from crt_core.folders import MARKER, FolderRefused, claim_folder


def _crt(capsys, *argv: str) -> tuple[int, str]:
    code = main([str(a) for a in argv])
    return code, capsys.readouterr().err


def _snapshot(folder: Path) -> dict[str, bytes]:
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


def _user_folder(tmp_path: Path, name: str = "mine") -> Path:
    """A folder of someone's own files, with names our commands also write."""
    folder = tmp_path / name
    folder.mkdir()
    for fname in ("config.json", "summary.json", "metrics.json", "predictions.jsonl", "notes.txt"):
        (folder / fname).write_text(f"the user's {fname}\n", encoding="utf-8")
    return folder


def _image_and_target(dataset: Path) -> tuple[Path, str]:
    line = json.loads((dataset / "en.validation.jsonl").read_text(encoding="utf-8").splitlines()[0])
    box = line["objects"][0]["bbox"]
    return dataset / "image_file" / line["image_file"], ",".join(str(box[k]) for k in ("x", "y", "width", "height"))


# ------------------------------------------------------------------------------------------------ claim_folder

def test_claim_folder_takes_new_empty_and_own_folders_and_refuses_the_rest(tmp_path):
    claim_folder(tmp_path / "new", "run", "--run-dir")
    assert json.loads((tmp_path / "new" / MARKER).read_text())["kind"] == "run"
    claim_folder(tmp_path / "new", "run", "--run-dir")                       # ours, same kind: again fine
    (tmp_path / "empty").mkdir()
    claim_folder(tmp_path / "empty", "model", "--out")
    with pytest.raises(FolderRefused, match=r"--out .*new: is a run folder of crt, not a model folder"):
        claim_folder(tmp_path / "new", "model", "--out")
    with pytest.raises(FolderRefused, match=r"--out .*mine: holds files crt did not make"):
        claim_folder(_user_folder(tmp_path), "model", "--out")
    (tmp_path / "file").write_text("x")
    with pytest.raises(FolderRefused, match="is a file"):
        claim_folder(tmp_path / "file", "model", "--out")
    with pytest.raises(FolderRefused, match=r"--out .*: is the input --data"):
        claim_folder(tmp_path / "new", "augmented dataset", "--out", inputs=[("--data", tmp_path / "new")])
    with pytest.raises(FolderRefused, match=r"is inside the input --data"):
        claim_folder(tmp_path / "new" / "sub", "augmented dataset", "--out", inputs=[("--data", tmp_path / "new")])
    assert not (tmp_path / "new" / "sub").exists()
    legacy = tmp_path / "old"
    legacy.mkdir()
    (legacy / "export.json").write_text("{}")
    claim_folder(legacy, "model", "--out", legacy=lambda f: (f / "export.json").is_file())
    assert (legacy / MARKER).is_file()


# ------------------------------------------------------------------------------------------------ data loss

def test_augment_into_its_own_source_is_refused(capsys, smoke_crt_run, smoke_dataset, tmp_path):
    data = tmp_path / "data"
    shutil.copytree(smoke_dataset, data, symlinks=True)
    before = _snapshot(data)
    code, err = _crt(capsys, "augment", "--checkpoint", smoke_crt_run, "--data", data, "--out", data, "--num", "1",
                     "--max-images", "1", "--quiet")
    assert code == 2 and "--out" in err and "is the input --data" in err
    assert _snapshot(data) == before


def test_augment_into_another_dataset_is_refused(capsys, smoke_crt_run, smoke_dataset, tmp_path):
    other = tmp_path / "other"
    shutil.copytree(smoke_dataset, other, symlinks=True)
    (other / ".crt-synthetic").unlink(missing_ok=True)                # a real PFN-PIC folder carries no marker
    before = _snapshot(other)
    code, err = _crt(capsys, "augment", "--checkpoint", smoke_crt_run, "--data", smoke_dataset, "--out", other,
                     "--num", "1", "--max-images", "1", "--quiet")
    assert code == 2 and "--out" in err and "PFN-PIC-format dataset" in err
    assert _snapshot(other) == before


def test_train_into_a_user_folder_is_refused(capsys, tmp_path):
    mine = _user_folder(tmp_path)
    before = _snapshot(mine)
    code, err = _crt(capsys, "train", "--profile", "smoke", "--run-dir", mine, "--quiet")
    assert code == 2 and "--run-dir" in err and "did not make" in err
    assert _snapshot(mine) == before


def test_restart_in_a_user_folder_deletes_nothing(capsys, tmp_path):
    mine = _user_folder(tmp_path)
    before = _snapshot(mine)
    code, err = _crt(capsys, "train", "--profile", "smoke", "--run-dir", mine, "--restart", "--quiet")
    assert code == 2 and "--run-dir" in err
    assert _snapshot(mine) == before                          # metrics.json and predictions.jsonl are still there


def test_export_into_a_user_folder_is_refused(capsys, smoke_crt_run, tmp_path):
    mine = _user_folder(tmp_path)
    before = _snapshot(mine)
    code, err = _crt(capsys, "export-model", smoke_crt_run, "--out", mine)
    assert code == 2 and "--out" in err and "did not make" in err
    assert _snapshot(mine) == before


def test_export_over_another_exported_model_needs_overwrite(capsys, smoke_crt_run, tmp_path):
    out = tmp_path / "model"
    assert _crt(capsys, "export-model", smoke_crt_run, "--out", out)[0] == 0
    before = _snapshot(out)
    code, err = _crt(capsys, "export-model", smoke_crt_run, "--out", out)
    assert code == 2 and "--overwrite" in err and "already holds an exported model" in err
    assert _snapshot(out) == before
    code, err = _crt(capsys, "export-model", smoke_crt_run, "--out", out, "--overwrite")
    assert code == 0, err


def test_a_synthetic_folder_with_other_settings_is_refused_by_train(capsys, tmp_path):
    root = tmp_path / "synth"
    assert _crt(capsys, "data", "synth", "--profile", "smoke", "--out", root, "--quiet",
                "--set", "data.train_images=3", "--set", "data.test_images=1")[0] == 0
    before = _snapshot(root)
    code, err = _crt(capsys, "train", "--profile", "smoke", "--set", f"data.data_root={root}",
                     "--run-dir", tmp_path / "run", "--quiet")
    assert code == 2 and "train_images: 3 there, 12 asked" in err and "data.data_root" in err
    assert _snapshot(root) == before


# ------------------------------------------------------------------------------------------------ silently wrong

@pytest.fixture()
def run_on_own_data(capsys, smoke_dataset, tmp_path) -> tuple[Path, Path]:
    """(run folder, its dataset): a two-step smoke run trained on a copy of the smoke data."""
    data = tmp_path / "data"
    shutil.copytree(smoke_dataset, data, symlinks=True)
    run = tmp_path / "run"
    code, err = _crt(capsys, "train", "--profile", "smoke", "--set", f"data.data_root={data}", "--set",
                     "train.max_steps=2", "--set", f"features.cache_dir={tmp_path / 'cache'}", "--run-dir", run,
                     "--quiet")
    assert code == 0, err
    return run, data


def test_evaluate_refuses_a_dataset_changed_since_training(capsys, run_on_own_data):
    run, data = run_on_own_data
    lines = (data / "en.train.jsonl").read_text(encoding="utf-8").splitlines()
    (data / "en.train.jsonl").write_text("\n".join(lines[:-1]) + "\n", encoding="utf-8")    # one image fewer
    code, err = _crt(capsys, "evaluate", run, "--split", "valid")
    assert code == 2 and "data_fingerprint" in err
    assert not (run / "metrics_valid.json").exists()


def test_a_damaged_checkpoint_is_refused_by_its_recorded_sha256(capsys, run_on_own_data):
    run, data = run_on_own_data
    raw = bytearray((run / "best.pt").read_bytes())
    middle = len(raw) // 2
    raw[middle: middle + 64] = bytes(b ^ 0xFF for b in raw[middle: middle + 64])
    (run / "best.pt").write_bytes(bytes(raw))
    image, target = _image_and_target(data)
    code, err = _crt(capsys, "generate", "--checkpoint", run / "best.pt", "--image", image, "--target", target,
                     "--dest", "tr")
    assert code == 2 and "sha256" in err and "best.pt.sha256" in err


def test_a_damaged_exported_model_is_refused_by_export_json(capsys, run_on_own_data, tmp_path):
    run, data = run_on_own_data
    out = tmp_path / "model"
    assert _crt(capsys, "export-model", run, "--out", out)[0] == 0
    assert not (out / "model.pt.sha256").exists()    # export.json records it
    raw = bytearray((out / "model.pt").read_bytes())
    start = len(raw) // 3
    raw[start: start + 4000] = bytes(b ^ 0x5A for b in raw[start: start + 4000])
    (out / "model.pt").write_bytes(bytes(raw))
    image, target = _image_and_target(data)
    code, err = _crt(capsys, "generate", "--checkpoint", out, "--image", image, "--target", target, "--dest", "tr")
    assert code == 2 and "sha256" in err and "export.json" in err


def test_evaluate_out_into_a_user_folder_or_onto_a_file_is_refused_before_decoding(capsys, smoke_crt_run, tmp_path):
    mine = _user_folder(tmp_path)
    before = _snapshot(mine)
    code, err = _crt(capsys, "evaluate", smoke_crt_run, "--split", "valid", "--out", mine)
    assert code == 2 and "--out" in err and "did not make" in err
    assert _snapshot(mine) == before
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine\n")
    code, err = _crt(capsys, "evaluate", smoke_crt_run, "--split", "valid", "--out", a_file)
    assert code == 2 and "is a file" in err and a_file.read_text() == "mine\n"
