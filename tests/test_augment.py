"""`crt augment`: every object × every possible destination, deduped and destination-filtered, exported as a
PFN-PIC folder that validates, resumable."""
import json
from pathlib import Path

import pytest

from crt_core.cli import main
from crt_core.data.bins import quadrant_bins
from crt_core.data.loading import load_scenes
from crt_core.data.records import BBox, Scene, SceneObject
from crt_core.data.validate import validate_dataset
from crt_core.experiments.augment import augment_dataset, filter_sentences, possible_destinations, source_bins
from crt_core.experiments.generate import Decoding, load_generator



pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def gen(smoke_crt_run):
    return load_generator(smoke_crt_run / "best.pt")


@pytest.fixture(scope="module")
def exported(gen, smoke_dataset, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("aug") / "out"
    augment_dataset(gen, smoke_dataset, out, num=3, decoding=Decoding("beam", beam_size=2), max_images=2,
                    progress=False)
    return out


def test_export_validates_with_no_errors(exported):
    report = validate_dataset(exported)
    assert report.errors == [], report.errors
    assert {p.name for p in exported.iterdir()} >= {"en.train.jsonl", "en.validation.jsonl", "image_file",
                                                     "augment.json"}


def test_every_object_and_possible_destination_is_queried(exported, smoke_dataset, gen):
    summary = json.loads((exported / "augment.json").read_text())
    src = load_scenes(smoke_dataset, "train")[:2]
    assert summary["queries"] == sum(3 for s in src for _ in s.objects)   # synthetic: 4 bins minus the source
    assert summary["kept"] > 0
    assert summary["kept"] + summary["duplicates"] + summary["dropped_destination"] == summary["generated"]
    out = load_scenes(exported, "train")
    assert [s.image_file for s in out] == [s.image_file for s in src]
    for scene, source in zip(out, src):
        for obj in scene.objects:
            g = obj.extra["generated"]
            assert g["checkpoint_sha256"] == gen.checkpoint_sha256 and g["model"] == "crt"
            assert g["decoding"]["method"] == "beam"
            orig = source.objects[g["source_object"]]
            assert obj.bbox == orig.bbox
            assert obj.dest_box != orig.extra["synthetic"]["bin"]


def test_beam_export_is_deterministic(gen, smoke_dataset, exported, tmp_path):
    again = tmp_path / "again"
    augment_dataset(gen, smoke_dataset, again, num=3, decoding=Decoding("beam", beam_size=2), max_images=2,
                    progress=False)
    assert (again / "en.train.jsonl").read_text() == (exported / "en.train.jsonl").read_text()


def test_resume_after_interruption_gives_the_same_file(gen, smoke_dataset, tmp_path):
    dec = dict(num=2, max_images=3, progress=False)
    full = tmp_path / "full"
    augment_dataset(gen, smoke_dataset, full, decoding=Decoding("sample", seed=1), **dec)
    lines = (full / "en.train.jsonl").read_text().splitlines(keepends=True)
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "en.train.jsonl.partial").write_text(lines[0] + lines[1][:25])   # one image done, one torn line
    summary = augment_dataset(gen, smoke_dataset, cut, decoding=Decoding("sample", seed=1), **dec)
    assert summary["resumed_images"] == 1 and summary["images_this_process"] == 2
    assert (cut / "en.train.jsonl").read_text() == "".join(lines)
    assert not (cut / "en.train.jsonl.partial").exists()


def test_filter_dedupes_and_drops_wrong_destinations():
    kept, dup, bad = filter_sentences(["move the red can to the top left box", "move the red can to the top left box",
                                       "move the red can to the bottom right box", "move the red can"], "tl")
    assert kept == ["move the red can to the top left box"] and dup == 1 and bad == 2


def test_source_bin_without_metadata_uses_the_bin_containing_the_centre():
    bins = quadrant_bins(0, 0, 100, 100)
    scene = Scene("1.png", [SceneObject(BBox(60, 10, 10, 10), "bl", ["x"]),
                            SceneObject(BBox(5, 5, 10, 10), "tr", ["x"], extra={"synthetic": {"bin": "br"}})])
    assert source_bins(scene, 0, bins) == {"tr"}
    assert possible_destinations(scene, 0, bins) == ["tl", "bl", "br"]
    assert possible_destinations(scene, 1, bins) == ["tl", "tr", "bl"]     # metadata wins


def test_cli_augment_and_bad_input(smoke_crt_run, smoke_dataset, tmp_path, capsys):
    ckpt = smoke_crt_run / "best.pt"
    out = tmp_path / "cli"
    rc = main(["augment", "--checkpoint", str(ckpt), "--data", str(smoke_dataset), "--out", str(out), "--num", "2",
               "--max-images", "1", "--quiet"])
    assert rc == 0
    assert "dropped" in capsys.readouterr().out
    assert main(["data", "validate", str(out)]) == 0
    assert main(["augment", "--checkpoint", str(ckpt), "--data", str(tmp_path / "nope"), "--out", str(out / "x"),
                 "--num", "2"]) == 2
    assert "en.train.jsonl" in capsys.readouterr().err
    with pytest.raises(SystemExit) as stop:          # refused by argparse, naming the flag
        main(["augment", "--checkpoint", str(ckpt), "--data", str(smoke_dataset), "--out", str(out / "y"),
              "--num", "0"])
    assert stop.value.code == 2 and "--num" in capsys.readouterr().err


def test_kill_during_the_copy_leaves_no_truncated_file_and_a_rerun_repairs_it(gen, smoke_dataset, tmp_path,
                                                                              monkeypatch):
    """Issue 16 item 6: the copied split goes to a temporary name and is renamed; a truncated copy left behind
    (by a kill or a full disk in an older version) is detected by its hash and replaced on the rerun."""
    import shutil

    from crt_core.experiments import augment as augment_module

    out = tmp_path / "out"
    dec = dict(num=1, decoding=Decoding("beam", beam_size=2), max_images=1, progress=False)
    real_copy = shutil.copyfileobj

    def torn(fin, fout, length=0):
        fout.write(fin.read(100))
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(augment_module.shutil, "copyfileobj", torn)
    with pytest.raises(OSError):
        augment_dataset(gen, smoke_dataset, out, **dec)
    assert not (out / "en.validation.jsonl").exists()           # never a truncated copy under the real name
    assert not list(out.glob(".*.partial"))
    monkeypatch.setattr(augment_module.shutil, "copyfileobj", real_copy)
    (out / "en.validation.jsonl").write_bytes((smoke_dataset / "en.validation.jsonl").read_bytes()[:100])
    augment_dataset(gen, smoke_dataset, out, **dec)                 # the rerun repairs it
    assert (out / "en.validation.jsonl").read_bytes() == (smoke_dataset / "en.validation.jsonl").read_bytes()
    assert validate_dataset(out).ok
