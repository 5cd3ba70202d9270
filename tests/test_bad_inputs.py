"""The bad-input table: one row per user mistake (or machine fault) tried against a ``crt`` command, run in-process
through :func:`crt_core.cli.commands.main`, with the exit code it must give and the words its one-line message must
contain (the option, the field or the file). No row may exit 1 (a user mistake reported as our bug), and every
check happens before any work: no row trains.

A row's ``argv`` may use placeholders filled per test: ``{tmp}`` (the test's folder), ``{data}`` (the session's
smoke dataset), ``{cache}`` (the smoke run's feature cache), ``{run}`` / ``{ckpt}`` (the session's trained smoke
CRT run and its best.pt), ``{img}`` (an image of the dataset), and the files a row's ``setup`` writes."""
from __future__ import annotations

import json
import os
from dataclasses import dataclass, field
from pathlib import Path

import pytest
import torch

from crt_core.cli.commands import main

pytestmark = pytest.mark.usefixtures("one_torch_thread")

SMOKE_SET = ["--set", "data.data_root={data}", "--set", "features.cache_dir={cache}"]


@dataclass(frozen=True)
class Row:
    id: str
    argv: tuple[str, ...]
    code: int
    words: tuple[str, ...]
    setup: str | None = None
    env: dict[str, str] = field(default_factory=dict)
    stream: str = "err"         # where the message goes: stderr, or stdout for a report (crt data validate)


def row(id: str, argv: str | list[str], code: int, *words: str, setup: str | None = None,
        env: dict[str, str] | None = None, stream: str = "err") -> Row:
    return Row(id, tuple(argv.split() if isinstance(argv, str) else argv), code, words, setup, env or {}, stream)


def train_set(id: str, override: str, *words: str) -> Row:
    """``crt train --profile smoke --set OVERRIDE``: refused by validate_profile before any data is made."""
    return row(id, ["train", "--profile", "smoke", "--run-dir", "{tmp}/r", "--quiet", "--set", override], 2,
               *(words or (override.split("=", 1)[0],)))


GEN = "generate --checkpoint {ckpt} --image {img} --target 10,10,30,30 --dest tr"
AUG = "augment --checkpoint {ckpt} --data {data} --out {tmp}/aug"
GRID = "grid --profile smoke --results {tmp}/results --quiet"
SHARD_GRID = "grid --profile smoke --results {tmp}/results --quiet --shard"

CONFIG_ROWS = [
    # data.*
    train_set("data-context-banana", "data.context=banana", "data.context", "detector", "annotated_nearest"),
    train_set("data-context-number", "data.context=3", "data.context"),
    train_set("data-detector-iou-2", "data.detector_iou=2", "data.detector_iou", "(0, 1]"),
    train_set("data-detector-iou-0", "data.detector_iou=0", "data.detector_iou"),
    train_set("data-detector-iou-text", "data.detector_iou=high", "data.detector_iou", "number"),
    train_set("data-miss-rate-1", "data.detector_miss_rate=1", "data.detector_miss_rate", "[0, 1)"),
    train_set("data-miss-rate-negative", "data.detector_miss_rate=-0.1", "data.detector_miss_rate"),
    train_set("data-valid-fraction-0", "data.valid_fraction=0", "data.valid_fraction"),
    train_set("data-valid-fraction-1", "data.valid_fraction=1", "data.valid_fraction"),
    train_set("data-min-freq-0", "data.min_freq=0", "data.min_freq"),
    train_set("data-max-len-0", "data.max_len=0", "data.max_len"),
    train_set("data-max-context-negative", "data.max_context=-1", "data.max_context"),
    train_set("data-source-unknown", "data.source=imagenet", "data.source", "pfnpic"),
    train_set("data-train-images-1", "data.train_images=1", "data.train_images"),
    train_set("data-test-images-0", "data.test_images=0", "data.test_images"),
    train_set("data-image-width-10", "data.image_width=10", "data.image_width", "64"),
    train_set("data-image-height-0", "data.image_height=0", "data.image_height"),
    train_set("data-data-root-empty", "data.data_root=", "data.data_root"),
    train_set("data-split-seed-float", "data.split_seed=1.5", "data.split_seed", "integer"),
    train_set("data-detector-seed-null", "data.detector_seed=null", "data.detector_seed", "null"),
    # features.*
    train_set("features-backbone-vgg", "features.backbone=vgg", "features.backbone", "resnet50"),
    train_set("features-crop-size-0", "features.crop_size=0", "features.crop_size"),
    train_set("features-crop-size-float", "features.crop_size=9.5", "features.crop_size", "integer"),
    train_set("features-grid-size-zero", "features.grid_size=[0,10]", "features.grid_size"),
    train_set("features-grid-size-one-number", "features.grid_size=[448]", "features.grid_size"),
    train_set("features-grid-size-text", "features.grid_size=big", "features.grid_size", "JSON list"),
    train_set("features-batch-size-0", "features.batch_size=0", "features.batch_size"),
    train_set("features-crop-margin-negative", "features.crop_margin=-0.1", "features.crop_margin"),
    train_set("features-bf16-number", "features.bf16=2", "features.bf16", "true or false"),
    train_set("features-random-weights-yes", "features.allow_random_weights=yes", "features.allow_random_weights"),
    # model.*
    train_set("model-relations-foo", "model.crt.relations=foo", "model.crt.relations", "cosine", "learned"),
    train_set("model-streams-foo", 'model.streams=["foo"]', "model.streams", "target"),
    train_set("model-streams-empty", "model.streams=[]", "model.streams", "non-empty"),
    train_set("model-streams-duplicate", 'model.streams=["target","target"]', "model.streams", "distinct"),
    train_set("model-streams-text", "model.streams=target", "model.streams", "JSON list"),
    train_set("model-plan-inputs-bar", "model.crt.plan_inputs=bar", "model.crt.plan_inputs", "slot", "score"),
    train_set("model-method-rnn", "model.method=rnn", "model.method", "aben"),
    train_set("model-dropout-1", "model.dropout=1", "model.dropout"),
    train_set("model-n-heads-3", "model.n_heads=3", "model.d_model", "model.n_heads"),
    train_set("model-d-model-0", "model.d_model=0", "model.d_model"),
    train_set("model-enc-layers-0", "model.n_enc_layers=0", "model.n_enc_layers"),
    train_set("model-max-regions-0", "model.max_regions=0", "model.max_regions"),
    train_set("model-displacement-x", "model.displacement_variant=x", "model.displacement_variant", "signed"),
    train_set("model-geo-wave-len-0", "model.geo_wave_len=0", "model.geo_wave_len"),
    train_set("model-relation-dim-0", "model.crt.relation_dim=0", "model.crt.relation_dim"),
    train_set("model-plan-threshold-2", "model.crt.plan_threshold=2", "model.crt.plan_threshold"),
    train_set("model-same-kind-weight-negative", "model.crt.same_kind_weight=-1", "model.crt.same_kind_weight"),
    train_set("model-plan-weight-nan", "model.crt.plan_weight=NaN", "model.crt.plan_weight"),
    train_set("model-doubly-stochastic-negative", "model.sat.doubly_stochastic=-1", "model.sat.doubly_stochastic"),
    train_set("model-aben-att-loss-inf", "model.aben.att_loss=Infinity", "model.aben.att_loss"),
    train_set("model-lstm-hidden-0", "model.lstm.hidden_dim=0", "model.lstm.hidden_dim"),
    train_set("model-position-in-crb-text", "model.crt.position_in_crb=yes", "model.crt.position_in_crb"),
    train_set("model-spatial-plan-number", "model.crt.spatial_plan=1", "model.crt.spatial_plan", "true or false"),
    row("model-plan-score-without-relations",
        ["train", "--profile", "smoke", "--run-dir", "{tmp}/r", "--set", "model.crt.spatial_plan=true",
         "--set", "model.crt.plan_inputs=score"], 2, "model.crt.plan_inputs", "model.crt.relations"),
    row("model-learned-relations-without-weight",
        ["train", "--profile", "smoke", "--run-dir", "{tmp}/r", "--set", "model.crt.relations=learned",
         "--set", "model.crt.same_kind_weight=0"], 2, "model.crt.same_kind_weight", "learned"),
    # a field's flat name from before ModelConfig's groups, and a whole group
    train_set("model-flat-relations", "model.relations=cosine", "model.relations is now model.crt.relations"),
    train_set("model-flat-lstm-hidden", "model.lstm_hidden=16", "model.lstm.hidden_dim"),
    train_set("model-flat-aben-att-loss", "model.aben_att_loss=0.5", "model.aben.att_loss"),
    train_set("model-whole-group", 'model.crt={"relations":"cosine"}', "model.crt", "group of fields",
              "model.crt.NAME"),
    # train.*
    train_set("train-lr-infinity", "train.lr=Infinity", "train.lr", "finite"),
    train_set("train-lr-nan", "train.lr=NaN", "train.lr"),
    train_set("train-lr-0", "train.lr=0", "train.lr"),
    train_set("train-lr-negative", "train.lr=-1e-3", "train.lr"),
    train_set("train-lr-text", "train.lr=abc", "train.lr", "number"),
    train_set("train-lr-null", "train.lr=null", "train.lr", "null"),
    train_set("train-threads-0", "train.threads=0", "train.threads"),
    train_set("train-parallel-runs-0", "train.parallel_runs=0", "train.parallel_runs"),
    train_set("train-aben-max-samples-0", "train.aben_max_samples=0", "train.aben_max_samples"),
    train_set("train-batch-size-0", "train.batch_size=0", "train.batch_size"),
    train_set("train-batch-size-float", "train.batch_size=1.5", "train.batch_size", "integer"),
    train_set("train-betas-one", "train.betas=[0.9]", "train.betas"),
    train_set("train-betas-one-is-1", "train.betas=[0.9,1.0]", "train.betas"),
    train_set("train-epochs-negative", 'train.epochs={"crt":-1}', "train.epochs"),
    train_set("train-epochs-unknown-method", 'train.epochs={"rnn":2}', "train.epochs"),
    train_set("train-epochs-number", "train.epochs=5", "train.epochs", "JSON object"),
    train_set("train-schedule-cosine", "train.schedule=cosine", "train.schedule", "noam"),
    train_set("train-method-schedule-linear", 'train.method_schedule={"ort":"linear"}', "train.method_schedule"),
    train_set("train-warmup-0", "train.warmup=0", "train.warmup"),
    train_set("train-warmup-fraction-0", "train.warmup_fraction=0", "train.warmup_fraction"),
    train_set("train-grad-clip-0", "train.grad_clip=0", "train.grad_clip"),
    train_set("train-label-smoothing-1", "train.label_smoothing=1", "train.label_smoothing"),
    train_set("train-eval-every-0", "train.eval_every_samples=0", "train.eval_every_samples"),
    train_set("train-evals-per-epoch-negative", "train.evals_per_epoch=-1", "train.evals_per_epoch"),
    train_set("train-patience-0", "train.patience=0", "train.patience"),
    train_set("train-min-evals-negative", "train.min_evals=-1", "train.min_evals"),
    train_set("train-blind-patience-0", "train.blind_patience=0", "train.blind_patience"),
    train_set("train-weight-ema-1", "train.weight_ema=1", "train.weight_ema"),
    train_set("train-method-patience-zero", 'train.method_patience={"aben": 0}', "train.method_patience"),
    train_set("train-method-patience-unknown-method", 'train.method_patience={"vgg": 4}', "train.method_patience"),
    train_set("train-method-min-evals-negative", 'train.method_min_evals={"aben": -1}', "train.method_min_evals"),
    train_set("train-set-device-tpu", "train.device=tpu", "train.device"),
    train_set("train-bf16-3", "train.bf16=3", "train.bf16"),
    train_set("train-bf16-maybe", "train.bf16=maybe", "train.bf16", "auto"),
    train_set("train-checkpoint-steps-0", "train.checkpoint_every_steps=0", "train.checkpoint_every_steps"),
    train_set("train-checkpoint-minutes-0", "train.checkpoint_every_minutes=0", "train.checkpoint_every_minutes"),
    train_set("train-max-steps-0", "train.max_steps=0", "train.max_steps"),
    train_set("train-set-seed-text", "train.seed=x", "train.seed", "integer"),
    train_set("train-average-best-last-number", "train.average_best_last=1", "train.average_best_last"),
    # decode.* and the profile's seeds
    train_set("decode-length-penalty-nan", "decode.length_penalty=NaN", "decode.length_penalty", "finite"),
    train_set("decode-length-penalty-inf", "decode.length_penalty=Infinity", "decode.length_penalty"),
    train_set("decode-beam-size-0", "decode.beam_size=0", "decode.beam_size"),
    train_set("decode-max-len-0", "decode.max_len=0", "decode.max_len"),
    train_set("decode-plan-widen-to-0", "decode.plan_widen_to=0", "decode.plan_widen_to"),
    train_set("seeds-empty", "seeds=[]", "seeds"),
    train_set("seeds-duplicate", "seeds=[0,0]", "seeds", "distinct"),
    # the --set syntax itself
    train_set("set-unknown-field", "train.foo=1", "train.foo", "unknown field"),
    train_set("set-unknown-section", "optimizer.lr=1", "optimizer", "unknown section"),
    train_set("set-no-equals", "train.lr", "train.lr", "key=value"),
    # every command that takes --set checks it
    row("grid-set-relations", GRID.split() + ["--set", "model.crt.relations=foo"], 2, "model.crt.relations"),
    row("grid-set-flat-relations", GRID.split() + ["--set", "model.relations=cosine"], 2, "model.crt.relations"),
    row("listener-set-context", ["listener", "--profile", "smoke", "--set", "data.context=banana"], 2, "data.context"),
    row("split-set-min-freq", ["data", "split", "{data}", "--profile", "smoke", "--out", "{tmp}/s", "--set",
                               "data.min_freq=0"], 2, "data.min_freq"),
    row("synth-set-detector-iou", ["data", "synth", "--profile", "smoke", "--out", "{tmp}/d", "--quiet", "--set",
                                   "data.detector_iou=2"], 2, "data.detector_iou"),
    row("calibrate-set-backbone", ["data", "calibrate", "{data}", "--profile", "smoke", "--set",
                                   "features.backbone=vgg"], 2, "features.backbone"),
    row("dry-run-set-lr", ["reproduce", "--profile", "paper", "--dry-run", "--work", "{tmp}/w", "--report-dir",
                           "{tmp}/rep", "--set", "train.lr=Infinity"], 2, "train.lr"),
]

FLAG_ROWS = [
    # decoding flags of generate and augment (argparse types: the flag named, exit 2 at parse time)
    row("generate-beam-0", GEN + " --beam 0", 2, "--beam", ">= 1"),
    row("generate-beam-negative", GEN + " --beam -2", 2, "--beam"),
    row("generate-beam-text", GEN + " --beam two", 2, "--beam", "integer"),
    row("generate-num-0", GEN + " --sample --num 0", 2, "--num"),
    row("generate-top-p-0", GEN + " --sample --top-p 0", 2, "--top-p", "(0, 1]"),
    row("generate-top-p-1.5", GEN + " --sample --top-p 1.5", 2, "--top-p"),
    row("generate-top-p-nan", GEN + " --sample --top-p nan", 2, "--top-p", "finite"),
    row("generate-max-len-0", GEN + " --max-len 0", 2, "--max-len"),
    row("generate-threads-0", GEN + " --threads 0", 2, "--threads"),
    row("generate-rerank-k-negative", GEN + " --rerank-k -1", 2, "--rerank-k"),
    row("generate-rerank-samples-negative", GEN + " --rerank-samples -3", 2, "--rerank-samples"),
    row("generate-rerank-lambda-negative", GEN + " --rerank-lambda -1", 2, "--rerank-lambda"),
    row("generate-rerank-lambda-inf", GEN + " --rerank-lambda inf", 2, "--rerank-lambda", "finite"),
    row("generate-seed-text", GEN + " --seed x", 2, "--seed"),
    row("augment-num-0", AUG + " --num 0", 2, "--num"),
    row("augment-max-images-0", AUG + " --max-images 0", 2, "--max-images"),
    row("augment-max-images-negative", AUG + " --max-images -1", 2, "--max-images"),
    row("augment-split-unknown", AUG + " --split test", 2, "--split"),
    row("augment-beam-0", AUG + " --beam 0", 2, "--beam"),
    row("augment-top-p-2", AUG + " --top-p 2", 2, "--top-p"),
    # runs
    row("scst-samples-0", "scst {tmp} --samples 0", 2, "--samples"),
    row("scst-epochs-negative", "scst {tmp} --epochs -1", 2, "--epochs"),
    row("scst-lr-0", "scst {tmp} --lr 0", 2, "--lr"),
    row("scst-lr-inf", "scst {tmp} --lr inf", 2, "--lr", "finite"),
    row("scst-listener-weight-negative", "scst {tmp} --listener-weight -1", 2, "--listener-weight"),
    row("scst-baseline-unknown", "scst {tmp} --baseline best", 2, "--baseline"),
    row("listener-epochs-negative", "listener --profile smoke --epochs -1", 2, "--epochs"),
    row("listener-epochs-0", "listener --profile smoke --epochs 0", 2, "--epochs"),
    row("grid-shard-5-of-2", SHARD_GRID + " 5/2", 2, "--shard", "5/2"),
    row("grid-shard-0-of-3", SHARD_GRID + " 0/3", 2, "--shard", "0/3"),
    row("grid-shard-letters", SHARD_GRID + " a/b", 2, "--shard", "a/b"),
    row("grid-shard-of-0", SHARD_GRID + " 1/0", 2, "--shard", "1/0"),
    row("grid-shard-no-slash", SHARD_GRID + " 1", 2, "--shard", "I/N"),
    row("grid-shard-three-parts", SHARD_GRID + " 1/2/3", 2, "--shard"),
    row("grid-method-unknown", GRID + " --method rnn", 2, "--method"),
    row("grid-variant-unknown", GRID + " --variant nope", 2, "--variant"),
    row("train-method-unknown", "train --profile smoke --method rnn", 2, "--method"),
    row("train-condition-unknown", "train --profile smoke --condition h", 2, "--condition"),
    row("train-variant-unknown", "train --profile smoke --variant nope", 2, "--variant"),
    row("train-profile-unknown", "train --profile huge", 2, "--profile"),
    row("train-seed-text", "train --profile smoke --seed one", 2, "--seed"),
    row("evaluate-split-unknown", "evaluate {tmp} --split dev", 2, "--split"),
    row("evaluate-unit-unknown", "evaluate {tmp} --unit word", 2, "--unit"),
    # human pages
    row("human-mos-n-0", "human mos --run {tmp} --out {tmp}/study --n 0", 2, "--n"),
    row("human-errors-n-negative", "human errors --run {tmp} --out {tmp}/study --n -5", 2, "--n"),
    row("human-errors-two-runs", "human errors --run {tmp} --run {tmp} --out {tmp}/study", 2, "--run", "one run"),
    # data and the job
    row("synth-images-2", "data synth --out {tmp}/d --images 2", 2, "--images"),
    row("synth-width-10", "data synth --out {tmp}/d --width 10", 2, "--width"),
    row("synth-height-text", "data synth --out {tmp}/d --height tall", 2, "--height"),
    row("synth-profile-unknown", "data synth --out {tmp}/d --profile huge", 2, "--profile"),
    row("stats-lang-unknown", "data stats {data} --lang fr", 2, "--lang"),
    row("validate-lang-unknown", "data validate {data} --lang de", 2, "--lang"),
    row("reproduce-steps-0", "reproduce --profile paper --dry-run --steps 0", 2, "--steps"),
    row("reproduce-images-2", "reproduce --profile paper --dry-run --images 2", 2, "--images"),
    row("reproduce-job-started-nan", "reproduce --only zzz --job-started nan", 2, "--job-started"),
    row("export-weights-dtype-unknown", "export-model {tmp} --out {tmp}/m --weights-dtype int8", 2, "--weights-dtype"),
    # the command line itself
    row("no-command", "", 2, "required"),
    row("unknown-command", "frobnicate", 2, "frobnicate"),
    row("unknown-option", "train --profile smoke --learning-rate 3", 2, "--learning-rate"),
    row("generate-missing-required", "generate --image {img}", 2, "--checkpoint"),
]

CONFLICT_ROWS = [
    row("generate-context-and-no-context", GEN + " --context {tmp}/boxes.json --no-context", 2, "--context",
        "--no-context", setup="boxes"),
    row("generate-data-missing", GEN + " --data {tmp}/no-such-dataset", 2, "--data", "no-such-dataset"),
    row("generate-data-is-a-file", GEN + " --data {tmp}/boxes.json", 2, "--data", "is a file", setup="boxes"),
    row("generate-sample-and-beam", GEN + " --sample --beam 3", 2, "--beam", "--sample"),
    row("generate-num-without-sample", GEN + " --num 3", 2, "--num", "--sample"),
    row("generate-dest-unknown", GEN.replace("--dest tr", "--dest middle"), 2, "--dest", "middle"),
    row("generate-target-three-numbers", GEN.replace("10,10,30,30", "10,10,30"), 2, "--target"),
    row("generate-target-letters", GEN.replace("10,10,30,30", "a,b,c,d"), 2, "--target"),
    row("generate-device-tpu", GEN + " --device tpu", 2, "--device", "tpu"),
    row("train-condition-with-sat", "train --profile smoke --method sat --condition a", 2, "--condition", "sat"),
    row("train-condition-with-ort", "train --profile smoke --method ort --condition b", 2, "--condition", "ort"),
    row("train-condition-with-aben", "train --profile smoke --method aben --condition d", 2, "--condition", "aben"),
    row("train-variant-with-aben", "train --profile smoke --method aben --variant best", 2, "--variant", "aben"),
    row("train-variant-with-sat", "train --profile smoke --method sat --variant best", 2, "--variant", "sat"),
    row("train-device-tpu", "train --profile smoke --run-dir {tmp}/r --device tpu", 2, "--device", "tpu"),
    row("scst-listener-without-weight", "scst {tmp} --listener {tmp}/l.pt", 2, "--listener", "--listener-weight"),
    row("scst-mean-baseline-one-sample", "scst {tmp} --baseline mean --samples 1", 2, "--baseline", "--samples"),
    row("reproduce-dry-run-not-paper", "reproduce --profile smoke --dry-run", 2, "--dry-run", "--profile paper"),
    row("reproduce-only-unknown", "reproduce --profile smoke --only zzz --out {tmp}/nb", 2, "--only zzz",
        "notebooks are", ".ipynb"),
]

FILE_ROWS = [
    row("evaluate-missing-folder", "evaluate {tmp}/no-such-run", 2, "no-such-run", "not found"),
    row("evaluate-folder-is-a-file", "evaluate {tmp}/boxes.json", 2, "boxes.json", "is a file", setup="boxes"),
    row("evaluate-missing-checkpoint", "evaluate {tmp}", 2, "best.pt", "checkpoint not found"),
    row("scst-missing-run", "scst {tmp}/no-such-run", 2, "no-such-run", "not found"),
    row("generate-context-missing", GEN + " --context {tmp}/none.json", 2, "none.json", "not found"),
    row("generate-context-directory", GEN + " --context {tmp}", 2, "is a directory"),
    row("generate-context-device", GEN + " --context /dev/zero", 2, "/dev/zero", "not a regular file"),
    row("generate-context-nested-deep", GEN + " --context {tmp}/deep.json", 2, "deep.json", "nested",
        setup="deep_json"),
    row("generate-context-truncated", GEN + " --context {tmp}/bad.json", 2, "bad.json", "line 1", setup="bad_json"),
    row("generate-context-not-a-list", GEN + " --context {tmp}/dict.json", 2, "dict.json", "boxes",
        setup="dict_json"),
    row("generate-context-three-numbers", GEN + " --context {tmp}/three.json", 2, "three.json", "boxes[0]",
        setup="three_json"),
    row("generate-checkpoint-missing", GEN.replace("{ckpt}", "{tmp}/none.pt"), 2, "none.pt"),
    row("generate-checkpoint-empty-folder", GEN.replace("{ckpt}", "{tmp}"), 2, "{tmp}"),
    row("generate-image-missing", GEN.replace("{img}", "{tmp}/none.png"), 2, "none.png"),
    row("split-out-is-a-file", "data split {data} --profile smoke --out {tmp}/boxes.json", 2, "boxes.json",
        setup="boxes"),
    row("data-validate-missing", "data validate {tmp}/no-data", 2, "no-data", "not found", stream="out"),
    row("data-split-missing", "data split {tmp}/no-data --out {tmp}/s", 2, "no-data"),
    row("data-stats-missing", "data stats {tmp}/no-data", 2, "no-data"),
    row("data-calibrate-missing", "data calibrate {tmp}/no-data --profile smoke", 2, "no-data"),
    row("human-mos-run-missing", "human mos --run {tmp}/a --run {tmp}/b --out {tmp}/study", 2, "run.json",
        "not found"),
    row("human-errors-run-json-truncated", "human errors --run {tmp}/run --out {tmp}/study --data {data}", 2,
        "run.json", "line 1, column", setup="fake_run:truncated-run.json"),
    row("human-errors-config-truncated", "human errors --run {tmp}/run --out {tmp}/study", 2,
        "config.json", "line 1, column", setup="fake_run:truncated-config.json"),
    row("human-errors-run-json-no-method", "human errors --run {tmp}/run --out {tmp}/study --data {data}", 2,
        "run.json", "method", setup="fake_run:no-method"),
    row("human-errors-n-too-large", "human errors --run {tmp}/run --out {tmp}/study --data {data} --n 100000", 2,
        "--n 100000", "only 1", setup="fake_run:"),
    row("human-import-no-study", "human import {tmp}/none.csv", 2, "study.json", "--study"),
    row("listener-results-missing", "listener --profile smoke --results {tmp}/none", 2, "--results", "none"),
    row("listener-metrics-truncated", ["listener", "--profile", "smoke", *SMOKE_SET, "--results", "{tmp}/results"],
        2, "metrics.json", "line 1, column", setup="results:truncated-metrics.json"),
    row("listener-unknown-image-key", ["listener", "--profile", "smoke", *SMOKE_SET, "--results", "{tmp}/results"],
        2, "predictions.jsonl", "key", "nosuch.png", setup="results:unknown-key"),
    row("grid-finished-run-other-settings", [*GRID.split(), *SMOKE_SET, "--method", "crt", "--condition", "g"], 2,
        "other settings", "train.epochs", setup="results:other-settings"),
    row("grid-finished-run-config-truncated", [*GRID.split(), *SMOKE_SET, "--method", "crt", "--condition", "g"], 2,
        "config.json", "unreadable", setup="results:truncated-config.json"),
    row("grid-finished-run-metrics-truncated", [*GRID.split(), *SMOKE_SET, "--method", "crt", "--condition", "g"],
        2, "metrics.json", "line 1, column", setup="results:truncated-metrics.json"),
]

ENVIRONMENT_ROWS = [
    row("java-timeout-text", "evaluate {tmp}", 2, "CRT_JAVA_TIMEOUT", "seconds", env={"CRT_JAVA_TIMEOUT": "abc"}),
    row("java-timeout-zero", "evaluate {tmp}", 2, "CRT_JAVA_TIMEOUT", env={"CRT_JAVA_TIMEOUT": "0"}),
    row("java-timeout-inf", "scst {tmp}", 2, "CRT_JAVA_TIMEOUT", env={"CRT_JAVA_TIMEOUT": "inf"}),
    row("meteor-server-yes", "evaluate {tmp}", 2, "CRT_METEOR_SERVER", env={"CRT_METEOR_SERVER": "yes"}),
    row("grid-java-timeout-text", GRID, 2, "CRT_JAVA_TIMEOUT", env={"CRT_JAVA_TIMEOUT": "soon"}),
    row("split-out-not-writable", "data split {data} --profile smoke --out /sys/crt-bad-input-test", 3,
        "/sys/crt-bad-input-test"),
    row("synth-out-not-writable", "data synth --profile smoke --quiet --out /sys/crt-bad-input-test", 3,
        "/sys/crt-bad-input-test"),
]

ROWS = CONFIG_ROWS + FLAG_ROWS + CONFLICT_ROWS + FILE_ROWS + ENVIRONMENT_ROWS
CUDA_ROWS = [row("train-device-cuda-without-cuda", "train --profile smoke --run-dir {tmp}/r --device cuda", 2,
                 "--device", "CUDA is not available"),
             row("generate-device-cuda-without-cuda", GEN + " --device cuda", 2, "--device", "CUDA is not available"),
             train_set("train-set-device-cuda-without-cuda", "train.device=cuda", "train.device",
                       "CUDA is not available")]
if not torch.cuda.is_available():
    ROWS += CUDA_ROWS


# ------------------------------------------------------------------------------------------------ the setups
def _fake_run(folder: Path, smoke_dataset: Path) -> Path:
    """A run folder as a finished smoke CRT run leaves it, without a checkpoint: run.json, config.json,
    metrics.json and predictions.jsonl of the dataset's first test object."""
    from crt_core.data.loading import load_scenes

    scene = load_scenes(smoke_dataset, "validation")[0]
    folder.mkdir(parents=True)
    (folder / "run.json").write_text(json.dumps({"profile": "smoke", "method": "crt", "condition": "g", "seed": 0,
                                                 "variant": "", "streams": ["context", "destination", "target"]}))
    (folder / "config.json").write_text(json.dumps({"method": "crt", "seed": 0,
                                                    "data_provenance": {"data_dir": str(smoke_dataset)}}))
    (folder / "metrics.json").write_text(json.dumps({"BLEU4": 1.0}))
    pred = {"key": f"{scene.image_file}#0", "dest_box": scene.objects[0].dest_box, "prediction": "move it"}
    (folder / "predictions.jsonl").write_text(json.dumps(pred) + "\n")
    return folder


def _finished_smoke_run(results: Path, smoke_dataset: Path, cache: Path, epochs_crt: int | None = None) -> Path:
    """A finished smoke CRT (g) s0 run for ``crt grid`` / ``crt listener`` (config.json as the grid stores it)."""
    from crt_core.config import get_profile
    from crt_core.training.run_config import run_fingerprint

    profile = get_profile("smoke")
    profile.data.data_root, profile.features.cache_dir = str(smoke_dataset), str(cache)
    run_dir = _fake_run(results / "smoke_crt_g_s0", smoke_dataset)
    stored = run_fingerprint({"profile": profile.to_dict()})
    if epochs_crt is not None:
        stored["profile"]["train"]["epochs"] = {**profile.train.epochs, "crt": epochs_crt}
    stored.update(method="crt", seed=0, streams=["context", "destination", "target"])
    (run_dir / "config.json").write_text(json.dumps(stored))
    (run_dir / "best.pt").write_bytes(b"x")
    return run_dir


def _truncate(path: Path) -> None:
    text = path.read_text()
    path.write_text(text[: len(text) // 2])


def _setup(name: str, tmp: Path, places: dict[str, str], request) -> None:
    kind, _, detail = name.partition(":")
    if kind == "boxes":
        (tmp / "boxes.json").write_text(json.dumps([[1, 2, 3, 4]]))
    elif kind == "deep_json":
        (tmp / "deep.json").write_text("[" * 100_000 + "]" * 100_000)
    elif kind == "bad_json":
        (tmp / "bad.json").write_text('[[1, 2, 3, 4], [5')
    elif kind == "dict_json":
        (tmp / "dict.json").write_text(json.dumps({"regions": []}))
    elif kind == "three_json":
        (tmp / "three.json").write_text(json.dumps([[1, 2, 3]]))
    elif kind == "fake_run":
        run = _fake_run(tmp / "run", Path(places["data"]))
        if detail.startswith("truncated-"):
            _truncate(run / detail[len("truncated-"):])
        elif detail == "no-method":
            (run / "run.json").write_text(json.dumps({"profile": "smoke"}))
    elif kind == "results":
        epochs = 1 if detail == "other-settings" else None
        run = _finished_smoke_run(tmp / "results", Path(places["data"]), Path(places["cache"]), epochs)
        if detail.startswith("truncated-"):
            _truncate(run / detail[len("truncated-"):])
        elif detail == "unknown-key":
            pred = {"key": "nosuch.png#0", "dest_box": "tl", "prediction": "move it"}
            (run / "predictions.jsonl").write_text(json.dumps(pred) + "\n")
    else:
        raise AssertionError(f"unknown setup {name!r}")


@pytest.fixture(scope="module")
def feature_cache(tmp_path_factory) -> Path:
    return tmp_path_factory.getbasetemp() / "crt-features"      # the smoke run's (tests/conftest.py)


def _places(r: Row, tmp: Path, request) -> dict[str, str]:
    places = {"tmp": str(tmp)}
    text = " ".join(r.argv)
    needs_run = "{run}" in text or "{ckpt}" in text
    if needs_run:
        run = request.getfixturevalue("smoke_crt_run")
        places.update(run=str(run), ckpt=str(run / "best.pt"))
    if needs_run or "{data}" in text or "{img}" in text or r.setup:
        data = request.getfixturevalue("smoke_dataset")
        places.update(data=str(data), img=str(sorted((data / "image_file").glob("*.png"))[0]))
    places["cache"] = str(request.getfixturevalue("feature_cache"))
    return places


def _fill(text: str, places: dict[str, str]) -> str:
    """``text`` with its ``{name}`` placeholders filled (JSON braces of a ``--set`` value are kept)."""
    for name, value in places.items():
        text = text.replace("{" + name + "}", value)
    return text


@pytest.mark.parametrize("r", ROWS, ids=[r.id for r in ROWS])
def test_bad_input(r: Row, tmp_path, request, capsys, monkeypatch):
    places = _places(r, tmp_path, request)
    if r.setup:
        _setup(r.setup, tmp_path, places, request)
    for name in ("CRT_JAVA_TIMEOUT", "CRT_METEOR_SERVER"):
        monkeypatch.delenv(name, raising=False)
    for name, value in r.env.items():
        monkeypatch.setenv(name, value)
    argv = [_fill(a, places) for a in r.argv]
    try:
        code = main(argv)
    except SystemExit as stop:      # argparse's own errors: usage and the flag's message, exit 2
        code = stop.code
    captured = capsys.readouterr()
    err, message = captured.err, getattr(captured, r.stream)
    assert code == r.code, f"{argv}: exit {code}, expected {r.code}; stderr: {err}"
    assert "Traceback" not in err
    for word in r.words:
        word = _fill(word, places)
        assert word in message, f"{argv}: {word!r} not in the message: {message}"


def test_the_table_is_big_and_its_rows_distinct():
    assert len(ROWS) >= 150
    assert len({r.id for r in ROWS}) == len(ROWS)
    assert len({(r.argv, r.setup, tuple(sorted(r.env.items()))) for r in ROWS}) == len(ROWS)
    assert all(r.code in (2, 3) and r.words for r in ROWS)


def test_the_config_checks_know_the_choices_of_the_modules_that_dispatch_on_them():
    """crt_core.config_checks is a foundation and repeats these tuples: they must stay the same."""
    from crt_core import config_checks
    from crt_core.features.backbones import BACKBONES
    from crt_core.features.detector import CONTEXT_MODES
    from crt_core.models.relations import RELATION_KINDS
    from crt_core.models.spatial_plan import PLAN_INPUTS

    assert config_checks.CONTEXT_MODES == CONTEXT_MODES
    assert config_checks.BACKBONE_NAMES == tuple(BACKBONES)
    assert config_checks.RELATION_KINDS == RELATION_KINDS
    assert config_checks.PLAN_INPUTS == PLAN_INPUTS


# ------------------------------------------------------------------ faults no command line can make on demand
def _os_error(cls: type[OSError], code: int, path: str) -> OSError:
    return cls(code, os.strerror(code), path)


@pytest.mark.parametrize("err, code, words", [
    (_os_error(PermissionError, 13, "/out/x"), 3, ("/out/x", "permission denied")),
    (_os_error(PermissionError, 1, "/out/y"), 3, ("/out/y", "permission denied")),
    (_os_error(OSError, 30, "/mnt/ro/z"), 3, ("/mnt/ro/z", "read-only")),
    (_os_error(OSError, 28, "/full/a.pt"), 3, ("/full/a.pt", "disk full")),
    (_os_error(OSError, 122, "/quota/b"), 3, ("/quota/b", "disk full")),
    (_os_error(FileExistsError, 17, "/out/exists"), 2, ("/out/exists", "already exists")),
    (_os_error(IsADirectoryError, 21, "/out/dir"), 2, ("/out/dir", "is a directory")),
    (_os_error(NotADirectoryError, 20, "/a/file/x"), 2, ("/a/file/x", "is a file")),
    (RuntimeError("[enforce fail at inline_container.cc:778] . PytorchStreamWriter failed writing file data/3: "
                  "file write failed"), 3, ("disk full", "file write failed")),
    (RuntimeError("[enforce fail at inline_container.cc:626] . unexpected pos 64 vs 0"), 3, ("disk full",)),
    (RuntimeError("write failed: No space left on device"), 3, ("disk full",)),
])
def test_machine_faults_are_classified(err, code, words):
    from crt_core.cli.failures import classify

    verdict = classify(err)
    assert verdict is not None and verdict[0] == code
    for word in words:
        assert word in verdict[1]


def test_other_runtime_errors_stay_bugs():
    from crt_core.cli.failures import classify

    assert classify(RuntimeError("shape mismatch")) is None
    assert classify(OSError(5, "Input/output error")) is None


def test_a_command_that_fails_on_a_full_disk_exits_3(monkeypatch, capsys, tmp_path, smoke_dataset):
    """The feature cache's torch.save meeting a full disk (torch's RuntimeError) exits 3, not 1."""
    import crt_core.cli.commands as commands

    def full(*args, **kwargs):
        raise RuntimeError("PytorchStreamWriter failed writing file data/0: file write failed")

    monkeypatch.setattr(commands, "build_splits", full)
    assert main(["data", "split", str(smoke_dataset), "--out", str(tmp_path / "s")]) == 3
    assert "disk full" in capsys.readouterr().err

