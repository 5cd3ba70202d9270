"""`crt generate`: one image, a target box and a bin → instruction(s); determinism and every bad input."""
import copy
import json
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from crt_core.cli import main
from crt_core.data.loading import load_scenes
from crt_core.data.records import BBox
from crt_core.experiments.generate import (Decoding, GenerateError, generate_for_image, load_context_boxes,
                                           load_generator, parse_box)


pytestmark = pytest.mark.usefixtures("one_torch_thread")


@pytest.fixture(scope="module")
def run_dir(smoke_crt_run) -> Path:
    return smoke_crt_run


@pytest.fixture(scope="module")
def gen(run_dir):
    return load_generator(run_dir / "best.pt")


@pytest.fixture(scope="module")
def scene(smoke_dataset):
    return load_scenes(smoke_dataset, "validation")[0]


def _image(smoke_dataset, scene) -> Path:
    return smoke_dataset / "image_file" / scene.image_file


def test_greedy_and_beam_are_deterministic(gen, smoke_dataset, scene):
    target = scene.objects[0].bbox
    for dec in (Decoding("greedy"), Decoding("beam", beam_size=2)):
        a = generate_for_image(gen, _image(smoke_dataset, scene), target, "tr", decoding=dec)
        b = generate_for_image(gen, _image(smoke_dataset, scene), target, "tr", decoding=dec)
        assert a["sentences"] == b["sentences"] and len(a["sentences"]) == 1
        assert a["sentences"][0].strip()


def test_dataset_image_uses_its_simulated_detections_as_context(gen, smoke_dataset, scene):
    from crt_core.features import simulate_detections

    assert gen.profile.data.context == "detector"
    w, h = gen.profile.data.image_width, gen.profile.data.image_height
    n_det = len(simulate_detections(scene.image_file, [o.bbox for o in scene.objects], w, h, gen.profile.data).boxes)
    out = generate_for_image(gen, _image(smoke_dataset, scene), scene.objects[0].bbox, "bl")
    assert out["n_context"] == min(n_det, gen.profile.data.max_context) and out["context_mode"] == "detector"
    assert "simulated detections" in out["context_source"]
    forced = generate_for_image(gen, _image(smoke_dataset, scene), scene.objects[0].bbox, "bl", context=[])
    assert forced["n_context"] == 0
    given = generate_for_image(gen, _image(smoke_dataset, scene), scene.objects[0].bbox, "bl",
                               context=[o.bbox for o in scene.objects[1:4]])
    assert given["n_context"] == 4                        # the three given boxes and the target


def test_dataset_image_uses_the_other_annotated_objects_as_context(gen, smoke_dataset, scene):
    gen = copy.copy(gen)
    gen.profile = copy.deepcopy(gen.profile)
    gen.profile.data.context = "annotated_nearest"
    out = generate_for_image(gen, _image(smoke_dataset, scene), scene.objects[0].bbox, "bl")
    assert out["n_context"] == min(len(scene.objects) - 1, gen.profile.data.max_context)
    assert "other annotated objects" in out["context_source"]
    assert out["bins_source"].endswith("bins.json")       # the synthetic data has its own bin layout
    forced = generate_for_image(gen, _image(smoke_dataset, scene), scene.objects[0].bbox, "bl", context=[])
    assert forced["n_context"] == 0


def test_generate_matches_the_dataset_pipeline(gen, smoke_dataset, scene, run_dir):
    """A dataset image through the single-image path gives the same greedy sentence as the feature store."""
    from crt_core.decoding.search import greedy_decode
    from crt_core.features import load_or_build_features
    from crt_core.data.records import Sample

    scenes = load_scenes(smoke_dataset, "train") + load_scenes(smoke_dataset, "validation")
    store = load_or_build_features(scenes, smoke_dataset, gen.profile.features, gen.profile.data, progress=False)
    dest = scene.objects[1].dest_box
    expected = gen.vocab.decode(greedy_decode(gen.model, store.batch([Sample(scene.image_file, 1, 0)]),
                                              max_len=24)[0].tolist())
    out = generate_for_image(gen, _image(smoke_dataset, scene), scene.objects[1].bbox, dest)
    assert out["sentences"] == [expected]


def test_sampling_gives_num_sentences_and_is_seeded(gen, smoke_dataset, scene):
    dec = Decoding("sample", num=4, top_p=0.9, seed=3)
    a = generate_for_image(gen, _image(smoke_dataset, scene), scene.objects[2].bbox, "tl", decoding=dec)
    b = generate_for_image(gen, _image(smoke_dataset, scene), scene.objects[2].bbox, "tl", decoding=dec)
    assert len(a["sentences"]) == 4 and a["sentences"] == b["sentences"]


def test_real_photo_without_dataset_says_no_context(gen, reference_image, tmp_path):
    from PIL import Image

    rgb = tmp_path / "scene.png"
    Image.open(reference_image).convert("RGB").save(rgb)       # the reference is RGBA
    out = generate_for_image(gen, reference_image, BBox(500, 400, 150, 150), "tr", with_attention=True)
    # detector-style context always holds the target box: one context region, and the text says so
    assert gen.profile.data.context == "detector" and out["n_context"] == 1
    assert out["context_source"].startswith("the target box alone (the image is not in a PFN-PIC-format")
    assert out["image_size"] == list(Image.open(rgb).size)
    att = out["attention"]
    assert att is not None and len(att["weights"]) == len(att["tokens"])
    assert all(abs(sum(row) - 1.0) < 1e-3 for row in att["weights"])   # target, destination, the target as context
    assert len(att["regions"]) == 3 and att["regions"][2] == "context 0"
    annotated = copy.copy(gen)
    annotated.profile = copy.deepcopy(gen.profile)
    annotated.profile.data.context = "annotated_nearest"                 # no target among the context regions
    out = generate_for_image(annotated, reference_image, BBox(500, 400, 150, 150), "tr")
    assert out["n_context"] == 0 and out["context_source"].startswith("none (the image is not")


def test_context_line_counts_the_regions_the_json_counts(run_dir, reference_image, capsys):
    """The text output's "context:" line and ``--json``'s n_context describe the same regions (it once printed
    "context: none" beside "n_context": 1)."""
    args = ["generate", "--checkpoint", str(run_dir / "best.pt"), "--image", str(reference_image),
            "--target", "500,400,150,150", "--dest", "tr"]
    assert main(args + ["--json"]) == 0
    n_context = json.loads(capsys.readouterr().out)["n_context"]
    assert main(args) == 0
    line = capsys.readouterr().out.splitlines()[0]
    assert n_context == 1 and "context: the target box alone (" in line and "context: none" not in line
    assert main(args + ["--no-context", "--json"]) == 0
    assert json.loads(capsys.readouterr().out)["n_context"] == 0
    assert main(args + ["--no-context"]) == 0
    assert "context: none (--no-context);" in capsys.readouterr().out


def test_describe_context_counts_what_it_is_given():
    from crt_core.experiments.generate import describe_context

    target, other = BBox(10, 10, 20, 20), BBox(100, 100, 20, 20)
    assert describe_context("o", target, []) == "none (o)"
    assert describe_context("o", target, [target]) == "the target box alone (o)"
    assert describe_context("o", target, [other]) == "1 region (o)"
    assert describe_context("o", target, [other, target]) == "2 regions, the target box among them (o)"


def test_cli_json_output(run_dir, smoke_dataset, scene, capsys):
    b = scene.objects[0].bbox
    rc = main(["generate", "--checkpoint", str(run_dir / "best.pt"), "--image", str(_image(smoke_dataset, scene)),
               "--target", f"{b.x},{b.y},{b.width},{b.height}", "--dest", "br", "--beam", "2", "--json"])
    assert rc == 0
    out = json.loads(capsys.readouterr().out)
    assert out["decoding"]["method"] == "beam" and len(out["sentences"]) == 1 and out["dest"] == "br"


def test_context_file(tmp_path, gen, smoke_dataset, scene):
    path = tmp_path / "ctx.json"
    path.write_text(json.dumps([{"x": 1, "y": 2, "width": 10, "height": 12}, [30, 30, 5, 5]]))
    assert [b.xyxy for b in load_context_boxes(path)] == [(1, 2, 11, 14), (30, 30, 35, 35)]
    out = generate_for_image(gen, _image(smoke_dataset, scene), scene.objects[0].bbox, "tl",
                             context=load_context_boxes(path))
    assert out["n_context"] == 3                                                     # two boxes + the target
    assert out["context_source"] == "3 regions, the target box among them (--context (2 boxes))"
    path.write_text("[[1, 2, 3]]")
    with pytest.raises(GenerateError, match=r"boxes\[0\]"):
        load_context_boxes(path)


# ------------------------------------------------------------------------------------------- bad input → exit 2

def _cli(args: list[str]) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "crt_core.cli", "generate", *args], capture_output=True, text=True)


@pytest.fixture(scope="module")
def bad_checkpoints(run_dir, tmp_path_factory):
    """Copies of best.pt claiming another vocabulary and another feature size."""
    from crt_core.training.checkpoint import load_checkpoint, save_checkpoint

    out = tmp_path_factory.mktemp("bad-ckpt")
    ckpt = load_checkpoint(run_dir / "best.pt")
    ckpt.pop("format", None)
    vocab = copy.deepcopy(ckpt)      # as if trained on another split: another vocabulary
    vocab["config"]["data"]["split_seed"] = 7
    save_checkpoint(out / "vocab.pt", vocab)
    fp = dict(ckpt, run_config=dict(ckpt["run_config"], data_fingerprint="0" * 16))
    save_checkpoint(out / "fingerprint.pt", fp)
    feat = copy.deepcopy(ckpt)
    feat["config"]["model"]["feat_dim"] = 2048
    feat["model"] = {k: (torch.zeros(v.shape[0], 2048) if v.ndim == 2 and v.shape[1] == 1280 else v)
                     for k, v in ckpt["model"].items()}
    save_checkpoint(out / "featdim.pt", feat)
    return out


@pytest.mark.parametrize("case, expect", [
    ("image", "cannot decode image"),
    ("missing_image", "not found"),
    ("box_outside", "not inside"),
    ("box_malformed", "x,y,w,h"),
    ("dest", "not one of tl|tr|bl|br"),
    ("vocab", "another vocabulary"),
    ("fingerprint", "data_fingerprint"),
    ("featdim", "feat_dim"),
    ("not_a_checkpoint", "not a usable checkpoint"),
])
def test_bad_input_exits_2_with_a_clear_message(case, expect, run_dir, smoke_dataset, scene, bad_checkpoints,
                                                tmp_path, capsys):
    ckpt, image = str(run_dir / "best.pt"), str(_image(smoke_dataset, scene))
    b = scene.objects[0].bbox
    target, dest = f"{b.x},{b.y},{b.width},{b.height}", "tl"
    if case == "image":
        image = str(tmp_path / "broken.png")
        Path(image).write_bytes(b"not a png")
    elif case == "missing_image":
        image = str(tmp_path / "nope.png")
    elif case == "box_outside":
        target = "300,240,100,100"       # the smoke images are 320x252
    elif case == "box_malformed":
        target = "1,2,3"
    elif case == "dest":
        dest = "middle"
    elif case in ("vocab", "fingerprint", "featdim"):
        ckpt = str(bad_checkpoints / f"{case}.pt")
    elif case == "not_a_checkpoint":
        ckpt = str(tmp_path / "x.pt")
        Path(ckpt).write_text("hello")
    # in this process, through the CLI's own error path (crt_core.cli.commands.main); the interpreter's entry point
    # is run as a real process by tests/test_cli.py::test_console_script_entry_point_runs
    code = main(["generate", "--checkpoint", ckpt, "--image", image, "--target", target, "--dest", dest])
    out = capsys.readouterr()
    assert code == 2, out.err
    assert "Traceback" not in out.err + out.out
    assert expect in out.err


def test_parse_box_rejects_non_positive_sizes():
    assert parse_box("1, 2, 3, 4") == BBox(1, 2, 3, 4)
    for text in ("1,2,0,4", "1,2,-3,4", "a,b,c,d", "1,2,nan,4"):
        with pytest.raises(GenerateError):
            parse_box(text)


def test_help():
    with pytest.raises(SystemExit) as exc:
        main(["generate", "--help"])
    assert exc.value.code == 0


def test_checkpoint_may_be_a_file_an_exported_model_folder_or_a_run_folder(run_dir, tmp_path):
    from crt_core.experiments.model_folder import CHECKPOINT_HELP, ExportError, checkpoint_file

    assert checkpoint_file(run_dir / "best.pt") == run_dir / "best.pt"
    assert checkpoint_file(run_dir) == run_dir / "best.pt"                      # a run folder: its best.pt
    exported = tmp_path / "model"
    exported.mkdir()
    (exported / "model.pt").write_bytes(b"x")
    (exported / "best.pt").write_bytes(b"x")
    assert checkpoint_file(exported) == exported / "model.pt"                   # an exported folder first
    with pytest.raises(ExportError, match=r"empty: folder has no model.pt or best.pt"):
        (tmp_path / "empty").mkdir()
        checkpoint_file(tmp_path / "empty")
    with pytest.raises(ExportError, match="checkpoint file not found"):
        checkpoint_file(tmp_path / "nope.pt")
    with pytest.raises(GenerateError, match="folder has no model.pt"):                 # crt generate: exit 2
        load_generator(tmp_path / "empty")
    assert "models/default/" in CHECKPOINT_HELP and "best.pt" in CHECKPOINT_HELP


def test_the_shipped_model_folder_is_a_valid_checkpoint():
    """README's first `crt generate` uses --checkpoint models/default/ (committed; best.pt files are not)."""
    from crt_core.experiments.model_folder import checkpoint_file
    from crt_core.paths import project_root

    folder = project_root() / "models" / "default"
    if not (folder / "model.pt").is_file():
        pytest.skip("models/default/ not exported yet")
    assert checkpoint_file(folder) == folder / "model.pt"


def test_one_decode_config_and_each_length_defined_once():
    """crt generate's Decoding is the run's DecodeConfig plus method, sampling and reranking (one source for the
    search fields and their defaults); its record keeps the key order crt generate has always written; reranking
    takes the decoding's max_len; the model's decoder positions derive from MAX_LEN."""
    import dataclasses

    from crt_core.config import MAX_LEN, DataConfig, DecodeConfig, ModelConfig
    from crt_core.decoding.rerank import RerankConfig

    dec = Decoding("beam", beam_size=2)
    assert isinstance(dec, DecodeConfig)
    assert {f.name for f in dataclasses.fields(DecodeConfig)} <= {f.name for f in dataclasses.fields(Decoding)}
    assert {k: getattr(Decoding(), k) for k in ("beam_size", "max_len", "length_penalty", "plan_widen_to")} == \
        dataclasses.asdict(DecodeConfig())
    assert list(dec.record()) == ["method", "beam_size", "max_len", "length_penalty", "plan_widen_to"]
    assert list(Decoding("sample").record()) == ["method", "top_p", "num", "max_len", "seed"]
    assert list(Decoding().record()) == ["method", "max_len"]
    with_rerank = Decoding("beam", max_len=7, rerank=RerankConfig(max_len=30))
    assert with_rerank.rerank_config().max_len == 7 and with_rerank.rerank.max_len == 30
    assert DataConfig().max_len == DecodeConfig().max_len == MAX_LEN and ModelConfig().max_len == MAX_LEN + 2
