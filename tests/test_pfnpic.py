"""The PFN-PIC reader, the validator and data_scripts/fetch_pfn_pic.py (offline paths only)."""
from __future__ import annotations

import importlib.util
import io
import json
import pickle
import random
import shutil
import sys
import urllib.error
import warnings
import zipfile
from pathlib import Path

import pytest
from PIL import Image

from crt_core.data.loading import load_scenes
from crt_core.data.pfnpic import DataError, DataWarning, Problem, read_jsonl, read_split
from crt_core.data.records import BBox
from crt_core.data.validate import validate_command, validate_dataset

FIXTURE = Path(__file__).parent / "fixtures" / "pfnpic_mini"
IMAGE_SIZES = {"1.png": (1280, 960), "2.png": (640, 480), "3.png": (640, 480)}
GOOD_LINE_2 = {"image_file": "2.png", "objects": [{"dest_box": "tr", "bbox": {"x": 10, "y": 20, "width": 30,
                                                                               "height": 40},
                                                   "instructions": ["take the red can to the top right box"]}]}


def write_png(path: Path, size: tuple[int, int]) -> None:
    Image.new("RGB", size, (40, 90, 160)).save(path)


@pytest.fixture()
def dataset(tmp_path: Path) -> Path:
    """A copy of the fixture dataset with its images drawn."""
    root = tmp_path / "pfnpic"
    shutil.copytree(FIXTURE, root)
    (root / "image_file").mkdir()
    for name, size in IMAGE_SIZES.items():
        write_png(root / "image_file" / name, size)
    return root


def first_line(root: Path) -> str:
    return (root / "en.train.jsonl").read_text(encoding="utf-8").splitlines()[0]


def set_train(root: Path, line2: str | dict | bytes) -> Path:
    """en.train.jsonl = the README example record on line 1 and ``line2`` on line 2."""
    path = root / "en.train.jsonl"
    if isinstance(line2, dict):
        line2 = json.dumps(line2, ensure_ascii=False)
    data = line2 if isinstance(line2, bytes) else line2.encode("utf-8")
    path.write_bytes(first_line(root).encode("utf-8") + b"\n" + data + b"\n")
    return path


def with_object(**changes) -> dict:
    """GOOD_LINE_2 with its object's keys replaced (a value of ... deletes the key)."""
    record = json.loads(json.dumps(GOOD_LINE_2))
    obj = record["objects"][0]
    for key, value in changes.items():
        if value is ...:
            del obj[key]
        else:
            obj[key] = value
    return record


def with_bbox(**changes) -> dict:
    record = with_object()
    for key, value in changes.items():
        if value is ...:
            del record["objects"][0]["bbox"][key]
        else:
            record["objects"][0]["bbox"][key] = value
    return record


def without(key: str) -> dict:
    record = json.loads(json.dumps(GOOD_LINE_2))
    del record[key]
    return record


def assert_reported(root: Path, file: Path, line: int, field: str, severity: str = "error",
                    contains: str = "") -> Problem:
    """The problem is in the report, in ``validate_command``'s output, and (errors) raised by the readers."""
    report = validate_dataset(root)
    found = [p for p in report.problems if p.line == line and p.field == field and p.severity == severity]
    assert found, f"no {severity} at line {line} field {field!r}; got {[str(p) for p in report.problems]}"
    problem = found[0]
    assert Path(problem.file) == file
    assert contains in problem.message
    assert str(problem).startswith(f"{file}:{line}: field '{field}': ")
    buf = io.StringIO()
    code = validate_command(str(root), out=buf)
    assert f"{severity}: {problem}" in buf.getvalue().splitlines()
    if severity == "error":
        assert code == 2
        with pytest.raises(DataError) as info:
            with warnings.catch_warnings():
                warnings.simplefilter("ignore", DataWarning)
                load_scenes(root, "train" if "train" in file.name else "validation")
        assert (Path(info.value.file), info.value.line, info.value.field) == (file, line, field)
        assert str(info.value).startswith(f"{file}:{line}: field '{field}': ")
    else:
        assert code == 0
    return problem


# ---------------------------------------------------------------------------------------------------------------
# Reading
# ---------------------------------------------------------------------------------------------------------------

def test_reads_the_readme_example_record(dataset: Path) -> None:
    scenes = read_split(dataset, "train")
    assert [s.image_file for s in scenes] == ["1.png", "2.png"]
    s = scenes[0]
    assert (s.pcd_file, s.source, s.line) == ("1.pcd", str(dataset / "en.train.jsonl"), 1)
    assert s.image_path == str(dataset / "image_file" / "1.png")
    assert s.objects[0].bbox == BBox(649.7302, 654.038, 171.1864, 235.914)
    assert s.objects[0].dest_box == "tl"
    assert s.objects[0].instructions[0] == "pick up the green sachet and put it in the upper left box"
    assert s.objects[1].extra == {"synthetic": {"category": "cup"}}        # unknown keys kept, not needed
    assert scenes[1].extra == {"note": "kept in extra"} and scenes[1].line == 2
    assert isinstance(scenes[1].objects[0].bbox.x, float)
    assert scenes[0].to_json()["objects"][1]["synthetic"] == {"category": "cup"}
    # read_jsonl's image_dir defaults to image_file/ beside the file
    assert read_jsonl(dataset / "en.train.jsonl")[0].image_path == s.image_path


def test_reads_japanese_files(dataset: Path) -> None:
    scenes = read_split(dataset, "train", lang="ja")
    assert scenes[0].objects[0].instructions == ["緑色の小袋を左上の箱に入れてください"]
    assert scenes[1].objects[0].instructions == ["赤い缶を右上の箱へ"]
    assert read_split(dataset, "validation", lang="ja")[0].objects[0].dest_box == "bl"
    assert load_scenes(dataset, "validation", lang="ja")[0].image_file == "3.png"


def test_clean_dataset_exits_0(dataset: Path) -> None:
    buf = io.StringIO()
    assert validate_command(str(dataset), out=buf, langs=("en", "ja")) == 0
    lines = buf.getvalue().splitlines()
    assert lines == [f"checked 4 files, 6 lines, 3 images, 8 objects, 10 instructions in {dataset}: "
                     "0 errors, 0 warnings"]
    report = validate_dataset(dataset, langs=("en", "ja"))
    assert report.ok and report.errors == [] and report.warnings == []


def test_parser_does_not_reach_up_to_the_validator() -> None:
    """The layers go records → pfnpic → validate → loading; the parser names neither layer above it."""
    from crt_core.data import pfnpic

    assert not hasattr(pfnpic, "validate_command") and not hasattr(pfnpic, "load_scenes")


def test_data_error_format_and_pickling() -> None:
    err = DataError("a/en.train.jsonl", 7, "objects[3].bbox.width", "must be > 0, got 0")
    assert isinstance(err, ValueError)
    assert str(err) == "a/en.train.jsonl:7: field 'objects[3].bbox.width': must be > 0, got 0"
    again = pickle.loads(pickle.dumps(err))
    assert (again.file, again.line, again.field, str(again)) == (err.file, err.line, err.field, str(err))


# ---------------------------------------------------------------------------------------------------------------
# One test per bad-input class (line 2 of en.train.jsonl is the bad record)
# ---------------------------------------------------------------------------------------------------------------

RECORD_CASES = {
    "malformed_json": ('{"image_file": "2.png", "objects": [', "<line>", "error", "not valid JSON"),
    "not_an_object": ('[1, 2]', "<line>", "error", "JSON object"),
    "missing_image_file": (without("image_file"), "image_file", "error", "missing"),
    "image_file_with_nul": ({**GOOD_LINE_2, "image_file": "2\x00.png"}, "image_file", "error", "usable"),
    "instruction_lone_surrogate": (json.dumps(with_object(instructions=["a\ud800"])), "objects[0].instructions[0]",
                                   "error", "Unicode"),
    "image_file_wrong_type": ({**GOOD_LINE_2, "image_file": 2}, "image_file", "error", "number 2"),
    "missing_objects": (without("objects"), "objects", "error", "missing"),
    "objects_wrong_type": ({**GOOD_LINE_2, "objects": {"a": 1}}, "objects", "error", "list"),
    "object_wrong_type": ({**GOOD_LINE_2, "objects": ["a can"]}, "objects[0]", "error", "expected an object"),
    "missing_bbox": (with_object(bbox=...), "objects[0].bbox", "error", "missing"),
    "bbox_wrong_type": (with_object(bbox=[1, 2, 3, 4]), "objects[0].bbox", "error", "array"),
    "bbox_missing_height": (with_bbox(height=...), "objects[0].bbox.height", "error", "missing"),
    "bbox_x_wrong_type": (with_bbox(x="12"), "objects[0].bbox.x", "error", "string '12'"),
    "bbox_y_boolean": (with_bbox(y=True), "objects[0].bbox.y", "error", "boolean"),
    "width_zero": (with_bbox(width=0), "objects[0].bbox.width", "error", "> 0"),
    "height_negative": (with_bbox(height=-3.5), "objects[0].bbox.height", "error", "> 0"),
    "width_nan": (json.dumps(with_bbox(width=float("nan"))), "objects[0].bbox.width", "error", "finite"),
    "x_infinite": (json.dumps(with_bbox(x=float("inf"))), "objects[0].bbox.x", "error", "finite"),
    "missing_dest_box": (with_object(dest_box=...), "objects[0].dest_box", "error", "missing"),
    "dest_box_wrong_type": (with_object(dest_box=1), "objects[0].dest_box", "error", "tl, tr, bl, br"),
    "dest_box_unknown": (with_object(dest_box="top"), "objects[0].dest_box", "error", "'top'"),
    "missing_instructions": (with_object(instructions=...), "objects[0].instructions", "error", "missing"),
    "instructions_wrong_type": (with_object(instructions="move it"), "objects[0].instructions", "error", "list"),
    "instruction_wrong_type": (with_object(instructions=["ok", 5]), "objects[0].instructions[1]", "error",
                               "string"),
    "empty_instruction_list": (with_object(instructions=[]), "objects[0].instructions", "error", "empty list"),
    "empty_instruction": (with_object(instructions=["ok", ""]), "objects[0].instructions[1]", "error", "empty"),
    "whitespace_instruction": (with_object(instructions=[" \t "]), "objects[0].instructions[0]", "error",
                               "whitespace"),
    "box_wholly_outside": (with_bbox(x=700.0), "objects[0].bbox", "error", "wholly outside the 640x480 image"),
    "box_partly_outside": (with_bbox(x=620.0), "objects[0].bbox", "warning", "clipped"),
    "duplicate_within_file": ({**GOOD_LINE_2, "image_file": "1.png"}, "image_file", "error", "already on line 1"),
    "not_utf8": (b'{"image_file": "2.png", "objects": [], "x": "caf\xe9"}', "<line>", "error", "UTF-8"),
}


@pytest.mark.parametrize("case", sorted(RECORD_CASES))
def test_bad_record_is_reported_with_file_line_and_field(dataset: Path, case: str) -> None:
    line2, field, severity, contains = RECORD_CASES[case]
    path = set_train(dataset, line2)
    assert_reported(dataset, path, 2, field, severity, contains)


def test_missing_image(dataset: Path) -> None:
    (dataset / "image_file" / "2.png").unlink()
    assert_reported(dataset, dataset / "en.train.jsonl", 2, "image_file", contains="image not found")


def test_corrupt_image(dataset: Path) -> None:
    (dataset / "image_file" / "2.png").write_bytes(b"not a png at all")
    assert_reported(dataset, dataset / "en.train.jsonl", 2, "image_file", contains="corrupt or unreadable")


def test_truncated_image_needs_the_full_decode(dataset: Path) -> None:
    """The header (and so the size) reads fine; only ``img.load()`` finds the missing pixel data."""
    path = dataset / "image_file" / "3.png"
    Image.effect_noise((640, 480), 60).convert("RGB").save(path)
    path.write_bytes(path.read_bytes()[: path.stat().st_size // 2])
    with Image.open(path) as img:
        assert img.size == (640, 480)
    assert_reported(dataset, dataset / "en.validation.jsonl", 1, "image_file", contains="corrupt or unreadable")


def test_duplicate_image_across_split_files(dataset: Path) -> None:
    val = dataset / "en.validation.jsonl"
    val.write_text(first_line(dataset) + "\n", encoding="utf-8")
    problem = assert_reported(dataset, val, 1, "image_file", contains="also in en.train.jsonl line 1")
    assert "one split only" in problem.message
    # en and ja annotate the same images: that is not a duplicate
    assert validate_dataset(dataset, langs=("ja",)).ok


def test_missing_jsonl_file_names_the_expected_path(dataset: Path) -> None:
    (dataset / "en.validation.jsonl").unlink()
    expected = dataset / "en.validation.jsonl"
    buf = io.StringIO()
    assert validate_command(str(dataset), out=buf) == 2
    assert f"error: {expected}:0: field '<file>': expected the file {expected}, but it is missing" \
        in buf.getvalue()
    with pytest.raises(DataError, match="en.validation.jsonl, but it is missing"):
        read_split(dataset, "validation")
    with pytest.raises(DataError, match="but it is missing"):
        load_scenes(dataset, "validation")


def test_missing_jsonl_hints_at_the_nested_dataset_folder(dataset: Path, tmp_path: Path) -> None:
    outer = tmp_path / "unzipped"
    outer.mkdir()
    shutil.move(str(dataset), outer / "dataset")
    buf = io.StringIO()
    assert validate_command(str(outer), out=buf) == 2
    assert f"pass {outer / 'dataset'} as the dataset directory" in buf.getvalue()


# ---------------------------------------------------------------------------------------------------------------
# Whole-dataset behaviour
# ---------------------------------------------------------------------------------------------------------------

def test_dirty_dataset_lists_every_problem_and_exits_2(dataset: Path) -> None:
    train = dataset / "en.train.jsonl"
    bad_object = {"dest_box": "up", "bbox": {"x": 1, "y": 2, "width": -1, "height": float("inf")},
                  "instructions": ["", 3]}
    lines = [first_line(dataset),
             json.dumps({"image_file": "2.png", "objects": [GOOD_LINE_2["objects"][0], bad_object]}),
             "{broken",
             json.dumps({"image_file": "9.png", "objects": [with_bbox(x=-10.0)["objects"][0]]})]
    train.write_text("\n".join(lines) + "\n", encoding="utf-8")
    (dataset / "image_file" / "3.png").write_bytes(b"\x89PNG garbage")
    buf = io.StringIO()
    assert validate_command(str(dataset), out=buf) == 2
    out = buf.getvalue().splitlines()
    expected = [
        f"error: {train}:2: field 'objects[1].bbox.height': must be a finite number, got inf",
        f"error: {train}:2: field 'objects[1].bbox.width': must be > 0, got -1",
        f"error: {train}:2: field 'objects[1].dest_box': must be one of tl, tr, bl, br, got string 'up'",
        f"error: {train}:2: field 'objects[1].instructions[0]': empty or whitespace-only instruction ''",
        f"error: {train}:2: field 'objects[1].instructions[1]': expected a string, got number 3",
        f"error: {train}:3: field '<line>': not valid JSON: Expecting property name enclosed in double quotes "
        "at column 2",
        f"error: {train}:4: field 'image_file': image not found: {dataset / 'image_file' / '9.png'}",
    ]
    assert out[:len(expected)] == expected
    val = dataset / "en.validation.jsonl"
    assert out[len(expected)].startswith(f"error: {val}:1: field 'image_file': corrupt or unreadable image")
    assert len(out) == len(expected) + 2
    assert out[-1] == (f"checked 2 files, 5 lines, 4 images, 6 objects, 9 instructions in {dataset}: "
                       "8 errors, 0 warnings")
    with pytest.raises(DataError, match=r"\(and 6 more errors; `crt data validate"):
        load_scenes(dataset, "train")


def test_garbage_never_gives_a_traceback(dataset: Path, tmp_path: Path) -> None:
    rng = random.Random(0)
    (dataset / "en.train.jsonl").write_bytes(rng.randbytes(20000))
    (dataset / "en.validation.jsonl").write_bytes(b"\n".join(rng.randbytes(50) for _ in range(30)))
    buf = io.StringIO()
    assert validate_command(str(dataset), out=buf) == 2
    out = buf.getvalue().splitlines()
    assert len(out) > 20 and out[-1].startswith("checked 2 files")
    assert all(line.startswith(("error: ", "warning: ", "checked ")) for line in out)
    # other shapes of nonsense: a file as the dataset dir, a folder as a jsonl file, deep nesting
    (tmp_path / "plain_file").write_bytes(b"\x00\x01")
    buf = io.StringIO()
    assert validate_command(str(tmp_path / "plain_file"), out=buf) == 2
    assert f"dataset directory not a directory: expected {tmp_path / 'plain_file' / 'en.train.jsonl'}" \
        in buf.getvalue()
    (dataset / "en.validation.jsonl").unlink()
    (dataset / "en.validation.jsonl").mkdir()
    (dataset / "en.train.jsonl").write_text("[" * 100000 + "\n" + '"just a string"\n', encoding="utf-8")
    buf = io.StringIO()
    assert validate_command(str(dataset), out=buf, langs=("en", "xx")) == 2
    text = buf.getvalue()
    assert "unknown language 'xx'" in text and "is not a file" in text and ":2: field '<line>'" in text


def test_output_survives_an_ascii_only_stream(dataset: Path) -> None:
    set_train(dataset, with_object(dest_box="左上"))
    raw = io.BytesIO()
    stream = io.TextIOWrapper(raw, encoding="ascii")
    assert validate_command(str(dataset), out=stream) == 2
    stream.flush()
    assert "\\u5de6\\u4e0a" in raw.getvalue().decode("ascii")


def test_load_scenes_clips_partly_outside_boxes_and_warns(dataset: Path) -> None:
    set_train(dataset, with_bbox(x=620.0, y=-5.0))
    with pytest.warns(DataWarning, match="1 boxes partly outside their image; clipped"):
        scenes = load_scenes(dataset, "train")
    assert scenes[1].objects[0].bbox == BBox(620.0, 0.0, 20.0, 35.0)
    with pytest.warns(DataWarning, match="kept them unclipped"):
        raw = load_scenes(dataset, "train", clip_partial=False)
    assert raw[1].objects[0].bbox == BBox(620.0, -5.0, 30.0, 40.0)
    assert load_scenes(dataset, "validation")[0].objects[0].bbox == BBox(300.0, 400.0, 50.0, 50.0)


def test_blank_lines_and_repeated_keys_warn(dataset: Path) -> None:
    path = set_train(dataset, '{"image_file": "2.png", "image_file": "2.png", "objects": []}')
    path.write_bytes(path.read_bytes() + b"\n")
    report = validate_dataset(dataset)
    assert report.ok
    assert [(p.line, p.field) for p in report.warnings] == [(2, "objects"), (2, "image_file"), (3, "<line>")]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        assert len(read_split(dataset, "train")) == 2
    assert [(w.category, str(w.message)) for w in caught] == [(DataWarning, str(p)) for p in report.warnings]


# ---------------------------------------------------------------------------------------------------------------
# data_scripts/fetch_pfn_pic.py, offline
# ---------------------------------------------------------------------------------------------------------------

def _fetch_module():
    """data_scripts/ is not a package: load the script by path (registered first, as dataclasses need)."""
    path = Path(__file__).resolve().parents[1] / "data_scripts" / "fetch_pfn_pic.py"
    spec = importlib.util.spec_from_file_location("fetch_pfn_pic", path)
    module = importlib.util.module_from_spec(spec)
    sys.modules["fetch_pfn_pic"] = module
    spec.loader.exec_module(module)
    return module


def _zip_of(root: Path, zip_path: Path) -> Path:
    with zipfile.ZipFile(zip_path, "w") as archive:
        archive.writestr("README.md", "PFN-PIC")
        for path in sorted(root.rglob("*")):
            if path.is_file():
                archive.write(path, "dataset/" + path.relative_to(root).as_posix())
    return zip_path


def test_fetch_offline_says_so_and_explains_manual_placement(tmp_path: Path, monkeypatch) -> None:
    fetch = _fetch_module()
    calls = []

    def no_network(request, timeout=None):
        calls.append((request.full_url, timeout))
        raise urllib.error.URLError("[Errno -3] Temporary failure in name resolution")

    monkeypatch.setattr(fetch.urllib.request, "urlopen", no_network)
    buf = io.StringIO()
    out_dir = tmp_path / "pfn-pic"
    assert fetch.main(["--out", str(out_dir)], out=buf) == 2
    text = buf.getvalue()
    assert calls == [("https://api.figshare.com/v2/articles/23675100", 10.0)]     # one try, short timeout
    assert "error: offline: cannot reach https://api.figshare.com/v2/articles/23675100" in text
    assert "dataset-main.zip" in text and "CC BY 4.0" in text
    assert f"{out_dir}/en.train.jsonl" in text and f"{out_dir}/image_file/1.png" in text
    assert f"crt data validate {out_dir}" in text
    assert not out_dir.exists()


def test_fetch_unpacks_and_verifies_a_zip(dataset: Path, tmp_path: Path) -> None:
    fetch = _fetch_module()
    zip_path = _zip_of(dataset, tmp_path / "dataset-main.zip")
    out_dir = tmp_path / "placed"
    buf = io.StringIO()
    assert fetch.main(["--zip", str(zip_path), "--out", str(out_dir)], out=buf) == 0
    text = buf.getvalue()
    assert "(1 files outside it not extracted)" in text
    assert " en.train.jsonl               2       3            4   1060 / 25500 / 71701" in text
    assert " en.validation.jsonl          1       1            2   20 / 353 / 898" in text
    assert "image_file/                  3 .png files" in text
    assert validate_dataset(out_dir, langs=("en", "ja")).ok
    layout = fetch.verify_layout(out_dir)
    assert layout.ok and layout.counts["ja.train.jsonl"] == (2, 3, 3) and layout.n_png == 3


def test_fetch_layout_check_reports_what_is_missing(dataset: Path, tmp_path: Path) -> None:
    fetch = _fetch_module()
    (dataset / "en.validation.jsonl").unlink()
    shutil.rmtree(dataset / "image_file")
    layout = fetch.verify_layout(dataset)
    assert not layout.ok
    assert layout.problems == [f"{dataset / 'en.validation.jsonl'}: missing",
                               f"{dataset / 'image_file'}/: missing (the images 1.png ... go here)"]
    bad_zip = tmp_path / "dataset-main.zip"
    bad_zip.write_bytes(b"PK not really")
    buf = io.StringIO()
    assert fetch.main(["--zip", str(bad_zip), "--out", str(tmp_path / "x")], out=buf) == 2
    assert "not a readable zip file" in buf.getvalue()


def test_fetch_online_path_with_a_fake_figshare(dataset: Path, tmp_path: Path, monkeypatch) -> None:
    """The download logic (API → download_url → size/MD5 check → unpack), served from memory."""
    fetch = _fetch_module()
    import hashlib

    payload = _zip_of(dataset, tmp_path / "served.zip").read_bytes()
    article = {"files": [{"name": "README.txt", "download_url": "https://x/readme"},
                         {"name": "dataset-main.zip", "size": len(payload), "download_url": "https://x/zip",
                          "computed_md5": hashlib.md5(payload).hexdigest()}]}
    served = {fetch.API_URL: json.dumps(article).encode(), "https://x/zip": payload}
    monkeypatch.setattr(fetch.urllib.request, "urlopen",
                        lambda request, timeout=None: io.BytesIO(served[request.full_url]))
    out_dir = tmp_path / "data" / "pfn-pic"
    assert fetch.main(["--out", str(out_dir)], out=io.StringIO()) == 0
    assert (out_dir / "image_file" / "1.png").is_file() and not (out_dir.parent / "dataset-main.zip").exists()
    article["files"][1]["computed_md5"] = "0" * 32
    served[fetch.API_URL] = json.dumps(article).encode()
    buf = io.StringIO()
    assert fetch.main(["--out", str(tmp_path / "again")], out=buf) == 2
    assert "differs from figshare's" in buf.getvalue()
