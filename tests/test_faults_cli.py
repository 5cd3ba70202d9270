"""Fault injection (issue 16), part 2: the grid's config check, options that must not lie, the validator's
gaps, the checkpoint interval, and exit 2 with one line (no traceback) for every user error listed."""
from __future__ import annotations

import json
from pathlib import Path

import pytest

from crt_core.cli import main
from crt_core.errors import UserError

pytestmark = pytest.mark.usefixtures("one_torch_thread")


def _exit_code(argv: list[str]) -> int:
    """main's exit code; a flag that argparse's type refuses exits 2 through SystemExit."""
    try:
        return main(argv)
    except SystemExit as stop:
        return stop.code


def _no_traceback(capsys) -> str:
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


# ------------------------------------------------------------------------------------------------ 5. grid
def _finished_run(results: Path, profile, spec, epochs: dict) -> Path:
    from crt_core.training.run_config import run_fingerprint

    run_dir = results / spec.run_id(profile.name)
    run_dir.mkdir(parents=True)
    stored = run_fingerprint({"profile": profile.to_dict()})
    stored["profile"]["train"]["epochs"] = epochs
    stored.update(method=spec.method, seed=spec.seed, streams=list(spec.streams))
    (run_dir / "config.json").write_text(json.dumps(stored))
    (run_dir / "run.json").write_text(json.dumps({"profile": profile.name, "method": spec.method,
                                                  "condition": spec.condition, "seed": spec.seed}))
    (run_dir / "metrics.json").write_text(json.dumps({"BLEU4": 1.0}))
    (run_dir / "best.pt").write_bytes(b"x")
    return run_dir


def test_grid_refuses_a_finished_run_made_with_other_settings(tmp_path):
    from crt_core.config import get_profile
    from crt_core.experiments.grid import RunSpec, run_grid

    profile, spec = get_profile("smoke"), RunSpec("crt", "g", 0)
    _finished_run(tmp_path, profile, spec, {**profile.train.epochs, "crt": 1})
    with pytest.raises(UserError, match=r"other settings.*train\.epochs"):
        run_grid(profile, [spec], results_dir=tmp_path, progress=False)


def test_grid_reuses_a_finished_run_with_the_same_settings(tmp_path):
    from crt_core.config import get_profile
    from crt_core.experiments.grid import RunSpec, run_grid

    profile, spec = get_profile("smoke"), RunSpec("crt", "g", 0)
    _finished_run(tmp_path, profile, spec, dict(profile.train.epochs))
    df = run_grid(profile, [spec], results_dir=tmp_path, progress=False)
    assert list(df["BLEU4"]) == [1.0]


def test_grid_refuses_a_finished_run_trained_on_other_data(tmp_path):
    """A run finished before the dataset was regenerated (another generator version, say) is stale."""
    from crt_core.config import get_profile
    from crt_core.experiments.grid import RunSpec, run_grid

    profile, spec = get_profile("smoke"), RunSpec("crt", "g", 0)
    run_dir = _finished_run(tmp_path, profile, spec, dict(profile.train.epochs))
    config = json.loads((run_dir / "config.json").read_text())
    (run_dir / "config.json").write_text(json.dumps({**config, "data_fingerprint": "0123456789abcdef"}))
    with pytest.raises(UserError, match=r"data_fingerprint: the run was trained on other data"):
        run_grid(profile, [spec], results_dir=tmp_path, progress=False)


# ------------------------------------------------------------------------------- 7. one line, exit 2
@pytest.mark.parametrize("override, field", [
    ("train.lr=abc", "train.lr"), ("train.batch_size=1.5", "train.batch_size"), ("model.d_model=0", "model.d_model"),
    ("decode.beam_size=0", "decode.beam_size"), ("train.bf16=3", "train.bf16"),
    ("train.checkpoint_every_steps=0", "train.checkpoint_every_steps"),
])
def test_wrong_typed_or_out_of_range_set_values_exit_2(override, field, tmp_path, capsys):
    assert main(["train", "--profile", "smoke", "--set", override, "--run-dir", str(tmp_path / "r")]) == 2
    assert field in _no_traceback(capsys)
    assert not (tmp_path / "r").exists()


def test_bad_device_and_threads_exit_2(tmp_path, capsys):
    args = ["generate", "--checkpoint", str(tmp_path / "x.pt"), "--image", "x.png", "--target", "1,1,2,2",
            "--dest", "tl"]
    assert main(args + ["--device", "banana"]) == 2
    assert "--device" in _no_traceback(capsys)
    assert _exit_code(args + ["--threads", "0"]) == 2
    assert "--threads" in _no_traceback(capsys)


@pytest.mark.parametrize("content, what", [(None, "not found"), (b"", "empty"), (b"PK\x03\x04garbage", "corrupt")])
def test_missing_empty_or_truncated_checkpoint_exits_2_naming_it(content, what, tmp_path, capsys):
    path = tmp_path / "best.pt"
    if content is not None:
        path.write_bytes(content)
    assert main(["generate", "--checkpoint", str(path), "--image", "x.png", "--target", "1,1,2,2",
                 "--dest", "tl"]) == 2
    err = _no_traceback(capsys)
    assert str(path) in err and what in err


def test_truncated_checkpoint_of_a_real_run_exits_2(smoke_crt_run, tmp_path, capsys):
    path = tmp_path / "best.pt"
    path.write_bytes((smoke_crt_run / "best.pt").read_bytes()[:5000])
    assert main(["generate", "--checkpoint", str(path), "--image", "x.png", "--target", "1,1,2,2",
                 "--dest", "tl"]) == 2
    assert str(path) in _no_traceback(capsys)


def test_truncated_metrics_json_is_named(tmp_path, capsys):
    from crt_core.experiments.results import load_results

    run = tmp_path / "default_crt_g_s0"
    run.mkdir()
    (run / "run.json").write_text(json.dumps({"profile": "default"}))
    (run / "metrics.json").write_text('{"BLEU4": 1')
    with pytest.raises(ValueError, match=r"metrics\.json: line 1, column"):
        load_results(tmp_path)


def test_evaluate_a_run_folder_without_best_pt_exits_2(tmp_path, capsys):
    (tmp_path / "run").mkdir()
    assert main(["evaluate", str(tmp_path / "run")]) == 2
    assert "best.pt" in _no_traceback(capsys)


def test_debug_shows_the_traceback(tmp_path, capsys):
    assert main(["--debug", "train", "--profile", "smoke", "--set", "train.lr=abc"]) == 2
    assert "Traceback" in capsys.readouterr().err


@pytest.mark.parametrize("bug", [KeyError("objects"), ValueError("math domain error"), OSError("bad file descriptor")])
def test_a_library_bug_deep_in_a_command_exits_1_not_bad_input(bug, smoke_dataset, capsys, monkeypatch):
    """A KeyError (or a ValueError, an OSError) raised inside the library is a bug, not the user's input: exit 1,
    one line naming the error and the --debug hint, no traceback; --debug shows the traceback."""
    import crt_core.data.stats as stats

    def broken(text):
        raise bug

    monkeypatch.setattr(stats, "tokenize", broken)          # two calls below `crt data stats`
    assert main(["data", "stats", str(smoke_dataset)]) == 1
    err = _no_traceback(capsys)
    assert "internal error" in err and "--debug" in err and "crt: error:" not in err
    assert main(["--debug", "data", "stats", str(smoke_dataset)]) == 1
    assert "Traceback" in capsys.readouterr().err


def test_a_user_error_still_exits_2(tmp_path, capsys):
    (tmp_path / "en.train.jsonl").write_text("{not json\n", encoding="utf-8")
    (tmp_path / "en.validation.jsonl").write_text("", encoding="utf-8")
    assert main(["data", "stats", str(tmp_path)]) == 2
    assert "en.train.jsonl" in _no_traceback(capsys)


def test_disk_full_is_an_environment_failure_exit_3(tmp_path, capsys, monkeypatch):
    import errno

    from crt_core.cli import commands as cli

    def full(args):
        raise OSError(errno.ENOSPC, "No space left on device", str(tmp_path / "last.pt"))

    monkeypatch.setattr(cli, "cmd_data_stats", full)
    assert main(["data", "stats", str(tmp_path)]) == 3
    err = _no_traceback(capsys)
    assert "disk full" in err and "last.pt" in err


def test_unknown_prediction_keys_and_object_indices_exit_2(smoke_dataset, capsys, monkeypatch):
    """Predictions for an image or an object index the scenes lack: one line naming the keys, exit 2."""
    from crt_core.cli import commands as cli
    from crt_core.data.loading import load_scenes
    from crt_core.evaluation.target_check import target_check_scores

    scenes = load_scenes(smoke_dataset, "validation")
    bad = {"nope.png#0": "move the cup to the top left box",
           f"{scenes[0].image_file}#99": "move the cup to the top left box"}
    monkeypatch.setattr(cli, "cmd_data_stats", lambda args: target_check_scores(bad, scenes))
    assert main(["data", "stats", str(smoke_dataset)]) == 2
    err = _no_traceback(capsys)
    assert "nope.png#0" in err and "#99" in err


# --------------------------------------------------------------------------------------- 8. options that lie
def test_beam_zero_and_num_without_sample_are_rejected(smoke_crt_run, capsys):
    base = ["generate", "--checkpoint", str(smoke_crt_run / "best.pt"), "--image", "x.png", "--target",
            "1,1,2,2", "--dest", "tl"]
    assert _exit_code(base + ["--beam", "0"]) == 2
    assert "--beam" in _no_traceback(capsys)
    assert main(base + ["--num", "3"]) == 2
    assert "--sample" in _no_traceback(capsys)


def test_wide_beam_never_prints_an_empty_sentence(smoke_crt_run, smoke_dataset):
    from crt_core.data.loading import load_scenes
    from crt_core.experiments.generate import Decoding, generate_for_image, load_generator

    gen = load_generator(smoke_crt_run / "best.pt")
    scene = load_scenes(smoke_dataset, "validation")[0]
    box = scene.objects[0].bbox
    for beam in (10, 16):
        out = generate_for_image(gen, smoke_dataset / "image_file" / scene.image_file,
                                 box, "tl",
                                 decoding=Decoding("beam", beam_size=beam), data_dir=smoke_dataset)
        assert all(s.strip() for s in out["sentences"]), out["sentences"]


def test_grid_condition_a_does_not_run_g(capsys, monkeypatch):
    from crt_core.cli import runs as experiments   # the grid command's own binding of run_grid

    seen = []
    monkeypatch.setattr(experiments, "run_grid", lambda profile, specs, **kw: seen.extend(specs) or
                        __import__("pandas").DataFrame())
    assert main(["grid", "--profile", "smoke", "--condition", "a", "--quiet"]) == 0
    assert seen and {s.condition for s in seen} == {"a"}


def test_evaluate_with_another_runs_checkpoint_does_not_write_into_run(smoke_crt_run, tmp_path, monkeypatch):
    import shutil

    from crt_core.training import evaluate_run

    other = tmp_path / "other"
    other.mkdir()
    shutil.copy(smoke_crt_run / "best.pt", other / "best.pt")
    run = tmp_path / "run"
    run.mkdir()
    fake = lambda c, r: type("R", (), {"__getitem__": lambda s, k: 1.0, "keys": lambda s: ["BLEU4"],  # noqa: E731
                                       "items": lambda s: [("BLEU4", 1.0)], "spice_status": "n/a"})()
    evaluate_run(run, "valid", checkpoint=str(other / "best.pt"), score_fn=fake)
    assert not list(run.glob("metrics_*.json"))
    assert (other / "metrics_valid.json").is_file()


def test_restart_removes_stale_test_metrics(tmp_path):
    from crt_core.training.evaluate import remove_stale_outputs

    for name in ("metrics_test.json", "predictions_test.json", "summary.json", "keep.txt"):
        (tmp_path / name).write_text("{}")
    remove_stale_outputs(tmp_path)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["keep.txt"]


# ------------------------------------------------------------------------------------------- 9. validator
def _mini_copy(tmp_path: Path) -> Path:
    import shutil

    from PIL import Image

    data = tmp_path / "d"
    shutil.copytree(Path(__file__).parent / "fixtures" / "pfnpic_mini", data)
    (data / "image_file").mkdir()
    for name, size in (("1.png", (1280, 960)), ("2.png", (640, 480)), ("3.png", (640, 480)), ("4.png", (640, 480))):
        Image.new("RGB", size).save(data / "image_file" / name)
    return data


def test_empty_split_is_an_error_naming_the_file(tmp_path, capsys):
    from crt_core.data.loading import load_scenes
    from crt_core.data.pfnpic import DataError

    data = _mini_copy(tmp_path)
    (data / "en.validation.jsonl").write_text("")
    with pytest.raises(DataError, match=r"en\.validation\.jsonl.*empty split"):
        load_scenes(data, "validation")
    assert main(["data", "validate", str(data)]) == 2
    captured = capsys.readouterr()
    assert "empty split" in captured.out + captured.err


def test_huge_instruction_and_huge_word_are_flagged(tmp_path):
    from crt_core.data.pfnpic import MAX_INSTRUCTION_WORDS, MAX_WORD_CHARS
    from crt_core.data.validate import validate_dataset

    data = _mini_copy(tmp_path)
    lines = (data / "en.train.jsonl").read_text().splitlines()
    record = json.loads(lines[0])
    record["objects"][0]["instructions"] = ["move " * 10_000, "a " + "x" * 1_000_000]
    lines[0] = json.dumps(record)
    (data / "en.train.jsonl").write_text("\n".join(lines) + "\n")
    messages = [p.message for p in validate_dataset(data).errors]
    assert any(f"limit of {MAX_INSTRUCTION_WORDS}" in m for m in messages)
    assert any(f"limit of {MAX_WORD_CHARS}" in m for m in messages)


def test_tokenizer_keeps_accented_words_like_the_ptb_tokenizer():
    from crt_core.data.vocab import tokenize

    assert tokenize("Put the café cup in the naïve box") == ["put", "the", "café", "cup", "in", "the", "naïve",
                                                              "box"]
    import shutil

    if shutil.which("java") is None:
        pytest.skip("no Java")
    from crt_core.evaluation.java import ptb_tokenize

    assert ptb_tokenize(["Put the café cup in the naïve box"]) == ["put the café cup in the naïve box"]


# ------------------------------------------------------------------------------- 10. checkpoint interval
def test_checkpoint_interval_is_a_config_field_and_a_kill_loses_at_most_it(smoke_dataset, tmp_path_factory):
    from crt_core.training.checkpoint import load_checkpoint
    from crt_core.config import apply_overrides, get_profile
    from crt_core.training import TrainOptions, prepare_run_data, train_run

    profile = apply_overrides(get_profile("smoke"), [f"data.data_root={smoke_dataset}",
                                                     "train.checkpoint_every_steps=2"])
    profile.features.cache_dir = str(tmp_path_factory.getbasetemp() / "crt-features")
    data = prepare_run_data(profile)
    run_dir = tmp_path_factory.mktemp("interval") / "run"

    class Killed(Exception):
        pass

    def kill_at(step, model):
        if step == 5:
            raise Killed

    with pytest.raises(Killed):
        train_run(profile, "crt", None, 0, run_dir, data=data,
                  options=TrainOptions(progress=False, device="cpu", score_fn=lambda c, r: {"CIDEr-D": 1.0},
                                       step_hook=kill_at))
    saved = load_checkpoint(run_dir / "last.pt")["run_state"]["step"]
    assert saved == 4 and 5 - saved <= profile.train.checkpoint_every_steps
    assert not (run_dir / ".lock").exists()          # the lock is released on the way out


def test_grid_reuses_its_own_finished_baseline_runs(tmp_path, smoke_dataset):
    """ORT trains on its own recipe (Noam, ORT's displacement, context only): the finished run must be recognised
    as this grid's, not refused as "other settings" against the bare profile."""
    from crt_core.config import get_profile
    from crt_core.experiments.grid import RunSpec, finished_config_mismatch, run_grid
    from crt_core.training import prepare_run_data

    profile = get_profile("smoke")
    profile.data.data_root = str(smoke_dataset)
    profile.features.cache_dir = str(tmp_path / "features")
    profile.train.epochs = {**profile.train.epochs, "ort": 1}
    profile.train.patience, profile.train.blind_patience, profile.train.blind_min_evals = 9, 3, 2   # ORT sees no target
    data = prepare_run_data(profile)
    spec = RunSpec("ort", "g", 0)
    run_grid(profile, [spec], results_dir=tmp_path / "runs", data=data, progress=False)
    run_dir = tmp_path / "runs" / spec.run_id("smoke")
    stored = json.loads((run_dir / "config.json").read_text())["profile"]["train"]
    assert (stored["patience"], stored["min_evals"]) == (3, 2)             # its own stopping rule, recorded ...
    assert finished_config_mismatch(run_dir, profile, spec, data) == []   # ... and recognised as this grid's
    df = run_grid(profile, [spec], results_dir=tmp_path / "runs", progress=False)    # no data given: splits only
    assert list(df["method"]) == ["ort"]
