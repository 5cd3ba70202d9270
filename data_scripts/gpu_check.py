"""One-command GPU check of the paper profile: a few hundred steps of each method in bf16 and fp32 on synthetic
PFN-PIC-sized data, under torchrun with every local GPU; prints samples/s, peak GPU memory and the projected time
of the whole Table II/III grid (5 seeds).

    python data_scripts/gpu_check.py                 # all local GPUs (re-launches itself under torchrun)
    python data_scripts/gpu_check.py --steps 300 --images 240 --out results/scale/gpu

Without CUDA it prints "no CUDA" and exits 0. Budget: under 8 minutes on one H100 at the defaults (data
generation ~1-2 min on 16 cores, features ~1 min, 4 methods x 2 precisions x --steps steps of the 59M model).

What runs is the library's own training loop (:func:`crt_core.training.train_run` with ``train.max_steps``, DDP
under torchrun) on the ``paper`` profile with the synthetic data at 1245 x 982 px
(:func:`crt_core.config.paper_scale_data`; ``--images`` fewer than 1,180 to keep data generation short: step time
does not depend on the number of images) and a random-weights ResNet-50 (recorded in the features' provenance).
The projection uses crt_core.jobs.scale's rule (steps per epoch at full size x the method's epoch cap x the measured
seconds per step); it leaves out validation and test decoding, so it is marked "GPU-measured, training only".
Without torchrun (one GPU) it runs in this process.
"""
from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--steps", type=int, default=300, help="optimiser steps per method and precision (default 300)")
    p.add_argument("--images", type=int, default=240, help="synthetic images at 1245x982 (default 240)")
    p.add_argument("--methods", default="crt,ort,sat,aben")
    p.add_argument("--precisions", default="bf16,fp32")
    p.add_argument("--work", default="cache/gpu_check", help="data, features and runs go here")
    p.add_argument("--out", default="results/scale/gpu", help="gpu_check.json goes here (rank 0)")
    p.add_argument("--no-torchrun", action="store_true", help="do not re-launch under torchrun (one process)")
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    import torch

    if not torch.cuda.is_available():
        print("gpu_check: no CUDA (torch.cuda.is_available() is False on this machine): nothing to check; run it "
              "on a machine with NVIDIA GPUs. The CPU scale report is `crt reproduce --profile paper --dry-run`.")
        return 0
    n_gpus = torch.cuda.device_count()
    if "LOCAL_RANK" not in os.environ and n_gpus > 1 and not args.no_torchrun:
        torchrun = shutil.which("torchrun") or None
        cmd = ([torchrun] if torchrun else [sys.executable, "-m", "torch.distributed.run"])
        cmd += ["--standalone", f"--nproc_per_node={n_gpus}", __file__, *(argv if argv is not None else sys.argv[1:])]
        print(f"gpu_check: {n_gpus} GPUs: re-launching under torchrun: {' '.join(cmd)}", flush=True)
        return subprocess.call(cmd)
    return run_check(args, n_gpus)


def run_check(args: argparse.Namespace, n_gpus: int) -> int:
    import torch

    from crt_core.config import METHODS
    from crt_core.experiments.grid import RunSpec
    from crt_core.jobs.scale import dry_run_profile, grid_hours, project_run
    from crt_core.training import TrainOptions, prepare_run_data, train_run

    rank, world = int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))
    work = (REPO / args.work).resolve()
    t_all = time.perf_counter()
    profile = dry_run_profile(args.images, args.steps, work)
    profile.train.device = "auto"
    if world > 1:      # one group for the whole check (train_run joins it and leaves it open)
        torch.cuda.set_device(int(os.environ.get("LOCAL_RANK", 0)))
        torch.distributed.init_process_group("nccl")
    if rank == 0:      # data and features once; the other ranks then read the cache
        prepare_run_data(profile, device="cuda")
    if world > 1:
        torch.distributed.barrier()
    data = prepare_run_data(profile, device="cpu")
    t_data = time.perf_counter() - t_all
    samples_per_image = sum(len(o.instructions) for s in data.train for o in s.objects) / max(len(data.train), 1)
    results: dict[str, dict] = {}
    for precision in [p for p in args.precisions.split(",") if p]:
        profile.train.bf16 = precision == "bf16"
        projections = {}
        for method in [m for m in args.methods.split(",") if m in METHODS]:
            torch.cuda.reset_peak_memory_stats()
            run_dir = work / "runs" / precision / RunSpec(method, "g", 0).run_id(profile.name)
            if rank == 0:
                shutil.rmtree(run_dir, ignore_errors=True)
            if world > 1:
                torch.distributed.barrier()
            t0 = time.perf_counter()
            summary = train_run(profile, method, None, 0, run_dir, data=data,
                                options=TrainOptions(progress=False, resume=False))
            seconds = time.perf_counter() - t0
            sps = summary["seconds_per_step_this_process"]
            peak = torch.cuda.max_memory_allocated() / 2**30
            row = {"method": method, "precision": precision, "world_size": world, "steps": summary["steps"],
                   "seconds_per_step": sps, "samples_per_second": profile.train.batch_size * world / sps,
                   "peak_gpu_memory_gib": round(peak, 2), "wall_seconds": round(seconds, 1),
                   "parameters": summary["parameters"]}
            projections[method] = project_run(profile, method, {"train_summary": summary}, samples_per_image,
                                              len(data.valid), None)
            projections[method]["measured_on"] = f"GPU-measured ({torch.cuda.get_device_name()} x{world}), training only"
            row["projected_hours"] = projections[method]["projected_hours"]
            results[f"{method}/{precision}"] = row
            if rank == 0:
                print(f"{method:5s} {precision}: {row['samples_per_second']:8.1f} samples/s, "
                      f"{sps * 1000:7.1f} ms/step, peak {peak:5.2f} GiB, full run ~{row['projected_hours']} h",
                      flush=True)
        grid = grid_hours(projections)
        results[f"grid/{precision}"] = {**grid, "measured_on": f"GPU-measured, training only, {world} GPU(s)"}
        if rank == 0:
            print(f"grid ({precision}): {grid['runs']} runs, ~{grid['hours_one_worker']} h on this machine "
                  f"(training only; shard across machines with `crt grid --shard i/n`)", flush=True)
    if rank == 0:
        out = (REPO / args.out).resolve()
        out.mkdir(parents=True, exist_ok=True)
        report = {"device": torch.cuda.get_device_name(), "gpus": n_gpus, "world_size": world,
                  "steps": args.steps, "images": args.images, "data_and_features_seconds": round(t_data, 1),
                  "total_seconds": round(time.perf_counter() - t_all, 1), "results": results}
        (out / "gpu_check.json").write_text(json.dumps(report, indent=1, sort_keys=True), encoding="utf-8")
        print(f"gpu_check: done in {report['total_seconds']:.0f} s; wrote {out / 'gpu_check.json'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
