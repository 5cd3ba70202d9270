"""Devices, DDP and autocast: what a run needs to know about where it runs.

Launch with ``torchrun`` for DDP (gloo on CPU, nccl on GPU); a single process gets a no-op
:class:`DistContext`, so the loop calls the same helpers either way.
"""
from __future__ import annotations

import os
from contextlib import nullcontext
from dataclasses import dataclass
from typing import Any

import torch
import torch.distributed as dist

from crt_core.errors import UserError


def resolve_device(name: str, local_rank: int = 0) -> torch.device:
    """``auto`` → ``cuda:<local_rank>`` when CUDA is available, else ``cpu``; ``cuda`` without CUDA raises."""
    if name == "auto":
        return torch.device(f"cuda:{local_rank}") if torch.cuda.is_available() else torch.device("cpu")
    try:
        device = torch.device(name)
    except (RuntimeError, TypeError) as err:
        raise UserError(f"--device/train.device {name!r}: not a device ({err}); use auto, cpu, cuda or "
                         f"cuda:N") from None
    if device.type not in ("cpu", "cuda"):
        raise UserError(f"--device/train.device {name!r}: only auto, cpu, cuda and cuda:N are supported")
    if device.type == "cuda":
        if not torch.cuda.is_available():
            raise UserError(f"--device/train.device {name!r}: CUDA is not available on this machine; use auto "
                            f"or cpu")
        if device.index is None:
            device = torch.device(f"cuda:{local_rank}")
    return device


@dataclass
class DistContext:
    rank: int = 0
    local_rank: int = 0
    world_size: int = 1
    owns_group: bool = False

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1


def init_distributed(device_name: str) -> DistContext:
    """Join the process group that ``torchrun`` describes (WORLD_SIZE/RANK/LOCAL_RANK), if any.

    Backend: nccl when the run trains on CUDA, gloo on CPU. A single process returns a no-op context.
    """
    world = int(os.environ.get("WORLD_SIZE", "1"))
    if world <= 1:
        return DistContext()
    rank, local_rank = int(os.environ["RANK"]), int(os.environ.get("LOCAL_RANK", "0"))
    owns = False
    if not dist.is_initialized():
        on_cuda = resolve_device(device_name, local_rank).type == "cuda"
        if on_cuda:
            torch.cuda.set_device(local_rank)
        dist.init_process_group(backend="nccl" if on_cuda else "gloo")
        owns = True
    return DistContext(rank=rank, local_rank=local_rank, world_size=world, owns_group=owns)


def gather_objects(ctx: DistContext, obj: Any) -> list[Any]:
    if not ctx.enabled:
        return [obj]

    out: list[Any] = [None] * ctx.world_size
    dist.all_gather_object(out, obj)
    return out


def broadcast_object(ctx: DistContext, obj: Any) -> Any:
    """Rank 0's ``obj`` on every rank (``obj`` itself without DDP)."""
    if not ctx.enabled:
        return obj

    box = [obj]
    dist.broadcast_object_list(box, src=0)
    return box[0]


def barrier(ctx: DistContext) -> None:
    if ctx.enabled:
        dist.barrier()


def mean_over_ranks(ctx: DistContext, values: list[float]) -> list[float]:
    if not ctx.enabled:
        return values

    t = torch.tensor(values, dtype=torch.float64, device="cuda" if dist.get_backend() == "nccl" else "cpu")
    dist.all_reduce(t)
    return (t / ctx.world_size).tolist()


def autocast_context(device: torch.device, bf16: bool):
    if bf16 and device.type in ("cuda", "cpu"):
        return torch.autocast(device_type=device.type, dtype=torch.bfloat16)
    return nullcontext()
