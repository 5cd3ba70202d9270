"""Training and evaluating one run: ``train_run`` trains any method, ``evaluate_run`` scores its checkpoint.

    from crt_core.training import train_run, evaluate_run
    summary = train_run(get_profile("default"), "crt", None, seed=0, run_dir="results/runs/default_crt_g_s0")
    result = evaluate_run("results/runs/default_crt_g_s0", split="test")

The package, one concept a module:

    :mod:`.feeder`       the run's data (splits, vocabulary, cached features) and its seeded, shardable batches
    :mod:`.objective`    the loss, eq. (13), and the learning-rate schedules (constant, noam)
    :mod:`.loop`         the loop: steps, periodic validation, best/last checkpoints, exact resume
    :mod:`.options`      how one call runs (``TrainOptions``: device, cadence, scorer, resume, determinism, hook)
    :mod:`.validation`   decoding one sentence per (image, object) and scoring it
    :mod:`.evaluate`     a finished run's checkpoint on a split
    :mod:`.run_config`   the profile round trip and the fingerprints that resuming compares
    :mod:`.distributed`  devices, DDP (torchrun; gloo on CPU, nccl on GPU) and autocast
    :mod:`.precision`    what ``train.bf16`` resolves to on a device
    :mod:`.bf16_auto`    ``train.bf16=auto`` on a CPU: the decision by ``crt bench``'s measurement, and its file
    :mod:`.cpu_capability`  the CPU's model name and bf16-relevant flags
    :mod:`.tiny`         a seconds-sized in-memory job for tests and benchmarks
"""
from crt_core.data.vocab import encode_instructions
from crt_core.training.evaluate import evaluate_run, load_run_model
from crt_core.training.feeder import (FeatureSource, RunData, TrainingData, epochs_for, instructions_of,
                                      max_train_samples, prepare_run_data, subset_samples)
from crt_core.training.loop import RunState, train_run
from crt_core.training.objective import SCHEDULES, caption_loss, learning_rate, noam_factor, schedule_record
from crt_core.training.options import StepHook, TrainOptions
from crt_core.training.run_config import data_fingerprint, profile_from_dict, run_fingerprint, run_model_config
from crt_core.training.validation import ScoreFn, generate_sentences, object_queries

__all__ = ["FeatureSource", "RunData", "RunState", "SCHEDULES", "ScoreFn", "StepHook", "TrainOptions", "TrainingData",
           "caption_loss", "data_fingerprint", "encode_instructions", "epochs_for", "evaluate_run",
           "generate_sentences", "instructions_of", "learning_rate", "load_run_model", "max_train_samples",
           "noam_factor", "object_queries", "prepare_run_data", "profile_from_dict", "run_fingerprint",
           "run_model_config", "schedule_record", "subset_samples", "train_run"]
