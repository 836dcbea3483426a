"""Several training processes on PyTorch's own engine: the process group, the data shards, the model wrapper.

`pifhands train` under `torchrun` (which sets RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR and
MASTER_PORT) joins one process group per run: NCCL when the processes train on GPUs, gloo on
CPUs. Not under torchrun (or with one process) nothing is initialised and the run is the
single process it always was.

    >>> ctx = init_from_env("auto")            # doctest: +SKIP
    >>> ctx.rank, ctx.world_size, ctx.device   # doctest: +SKIP
    (1, 8, device(type='cuda', index=1))

The split of the data keeps the single-process run's batches: `train.batch_size` is the global
batch, the seeded order of an epoch (`EpochSampler`, or the weighted mixing of fused sources,
`pifhands.masking.mixing.WeightedSourceSampler`) is drawn identically by every process, and
process r takes the r-th slice of each global batch (`ShardSampler`). Each item's augmentation
comes from its own seed in that order, not from the process that loads it. With the loss summed
over an image batch and divided by its size, DDP's averaging of the gradients over processes
gives the gradient of the global batch, so N processes follow the one-process run (BatchNorm
aside: its statistics are per process unless `train.sync_batchnorm`), and a run resumes on
another number of processes where it stopped.
"""
from __future__ import annotations

import datetime
import logging
import os
from dataclasses import dataclass
from typing import Any, Callable, Iterator, Mapping, Sequence, TypeVar

import torch
from torch import nn
from torch.utils.data import Sampler

from pifhands.errors import UserError

LOG = logging.getLogger(__name__)
T = TypeVar("T")

#: the environment variables torchrun sets for each process
TORCHRUN_VARIABLES = ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT")
#: how long a collective waits for a late process (rank 0 validates while the others wait)
DEFAULT_TIMEOUT_MINUTES = 30.0


@dataclass(frozen=True)
class DistContext:
    """Where this process stands in a run: its rank among `world_size`, on which device, over which backend.

    `backend` is None for a single process (no process group); `device` None: the recipe's
    `train.device` decides (a single process).
    """

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0
    local_world_size: int = 1
    backend: str | None = None
    device: torch.device | None = None

    @property
    def is_main(self) -> bool:
        """Rank 0: the one process that logs, checkpoints, plots and holds the run folder."""
        return self.rank == 0

    @property
    def is_distributed(self) -> bool:
        return self.world_size > 1 and self.backend is not None

    @property
    def comm_device(self) -> torch.device:
        """The device of the small tensors sent between processes (NCCL sends CUDA tensors only)."""
        return self.device if self.backend == "nccl" and self.device is not None else torch.device("cpu")


SINGLE = DistContext()


def _env_int(env: Mapping[str, str], name: str, default: int) -> int:
    value = env.get(name)
    if value is None or value == "":
        return default
    try:
        return int(value)
    except ValueError:
        raise UserError(f"the environment variable {name}={value!r} is not a number (torchrun sets it)") from None


def process_device(name: str, local_rank: int, local_world_size: int) -> torch.device:
    """This process's training device: `auto`/`cuda` become `cuda:<local rank>` (when CUDA is there), `cpu` stays."""
    if name in ("auto", "cuda"):
        if torch.cuda.is_available():
            if local_rank >= torch.cuda.device_count():
                raise UserError(f"process {local_rank} of this machine has no GPU of its own: "
                                f"{torch.cuda.device_count()} GPUs here; start at most that many "
                                f"processes per machine (torchrun --nproc-per-node)")
            return torch.device("cuda", local_rank)
        if name == "cuda":
            raise UserError("--device cuda: no CUDA device is available here; use --device cpu or auto")
        return torch.device("cpu")
    device = torch.device(name)
    if device.type == "cuda" and local_world_size > 1:
        raise UserError(f"--device {name}: {local_world_size} processes on this machine cannot share one named "
                        f"GPU; use --device auto (process i trains on cuda:i) or CUDA_VISIBLE_DEVICES")
    return device


def choose_backend(device: torch.device, backend: str = "auto") -> str:
    """`auto`: NCCL for processes on CUDA devices, gloo for CPUs; the one named must be available."""
    import torch.distributed as dist

    name = ("nccl" if device.type == "cuda" else "gloo") if backend in ("auto", None, "") else str(backend)
    available = {"nccl": dist.is_nccl_available, "gloo": dist.is_gloo_available, "mpi": dist.is_mpi_available}
    if name not in available:
        raise UserError(f"train.dist_backend {name!r}: choose auto, nccl, gloo or mpi")
    if not available[name]():
        raise UserError(f"the {name} backend of torch.distributed is not available in this torch build; "
                        f"set train.dist_backend to one that is (gloo runs on CPUs)")
    if name == "nccl" and device.type != "cuda":
        raise UserError("train.dist_backend nccl needs GPU processes; use gloo for CPU training")
    return name


def init_from_env(device: str = "auto", backend: str = "auto", env: Mapping[str, str] | None = None,
                  timeout_minutes: float = DEFAULT_TIMEOUT_MINUTES) -> DistContext:
    """Join the run's process group from torchrun's environment variables; a single process: none.

    With WORLD_SIZE unset or 1 nothing is initialised and the context's device is None (the
    recipe's `train.device` decides, as it always did).
    """
    env = os.environ if env is None else env
    world = _env_int(env, "WORLD_SIZE", 1)
    if world <= 1:
        return SINGLE
    import torch.distributed as dist

    if not dist.is_available():
        raise UserError("this torch build has no torch.distributed; train in one process")
    rank = _env_int(env, "RANK", 0)
    local_rank = _env_int(env, "LOCAL_RANK", 0)
    local_world = _env_int(env, "LOCAL_WORLD_SIZE", world)
    missing = [v for v in ("MASTER_ADDR", "MASTER_PORT") if not env.get(v)]
    if missing:
        raise UserError(f"WORLD_SIZE={world} but {', '.join(missing)} is not set; start the run with torchrun")
    where = process_device(device, local_rank, local_world)
    name = choose_backend(where, backend)
    if where.type == "cuda":
        torch.cuda.set_device(where)
    if dist.is_initialized():  # a caller that joined the group already (a notebook, a test)
        if dist.get_world_size() != world or dist.get_rank() != rank:
            raise UserError("a process group of another shape is initialised in this process")
    else:
        dist.init_process_group(name, init_method="env://", rank=rank, world_size=world,
                                timeout=datetime.timedelta(minutes=float(timeout_minutes)))
    LOG.debug("process %d of %d (local %d) on %s over %s", rank, world, local_rank, where, name)
    return DistContext(rank, world, local_rank, local_world, name, where)


def shutdown(ctx: DistContext) -> None:
    """Leave the process group (nothing for a single process)."""
    if ctx.is_distributed:
        import torch.distributed as dist

        if dist.is_initialized():
            dist.destroy_process_group()


def barrier(ctx: DistContext) -> None:
    """Wait until every process gets here (nothing for a single process)."""
    if ctx.is_distributed:
        import torch.distributed as dist

        if ctx.backend == "nccl":
            dist.barrier(device_ids=[ctx.device.index])
        else:
            dist.barrier()


def all_mean(ctx: DistContext, values: Sequence[float]) -> list[float]:
    """The mean of each value over the processes (every process gets the same numbers)."""
    if not ctx.is_distributed:
        return [float(v) for v in values]
    import torch.distributed as dist

    t = torch.tensor([float(v) for v in values], dtype=torch.float64, device=ctx.comm_device)
    dist.all_reduce(t, op=dist.ReduceOp.SUM)
    return (t / ctx.world_size).tolist()


def all_max(ctx: DistContext, value: float) -> float:
    """The largest of one value over the processes (every process gets the same number)."""
    if not ctx.is_distributed:
        return float(value)
    import torch.distributed as dist

    t = torch.tensor([float(value)], dtype=torch.float64, device=ctx.comm_device)
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return float(t.item())


def in_turn(ctx: DistContext, fn: Callable[[], T]) -> T:
    """Run `fn` on rank 0 first, then on the first process of every other machine, then on the rest.

    For work that fills a cache on disk (rendering the synthetic world): one process writes it,
    the others read it, whether the machines share a file system or not.
    """
    if not ctx.is_distributed:
        return fn()
    result: Any = None
    for turn in (ctx.rank == 0, ctx.rank != 0 and ctx.local_rank == 0, ctx.local_rank != 0):
        if turn:
            result = fn()
        barrier(ctx)
    return result


def per_process_batch(global_batch: int, ctx: DistContext) -> int:
    """The images each process loads per step: the global `train.batch_size` split evenly."""
    if global_batch % ctx.world_size:
        raise UserError(f"train.batch_size {global_batch} (the global batch) does not split evenly over "
                        f"{ctx.world_size} processes; use a multiple of {ctx.world_size}")
    return global_batch // ctx.world_size


class ShardSampler(Sampler):
    """This process's share of an epoch's order: the `rank`-th slice of every global batch.

    `base` is a sampler every process draws identically (it yields (index, item seed) pairs from
    its start); items of a last, incomplete global batch are left out (full batches only).
    """

    def __init__(self, base: Sampler, rank: int, world_size: int, per_process: int) -> None:
        if not 0 <= rank < world_size:
            raise ValueError(f"rank {rank} outside a world of {world_size}")
        self.base, self.rank, self.world_size, self.per_process = base, int(rank), int(world_size), int(per_process)

    @property
    def global_batch(self) -> int:
        return self.per_process * self.world_size

    def __iter__(self) -> Iterator[Any]:
        items = list(self.base)
        lo, hi = self.rank * self.per_process, (self.rank + 1) * self.per_process
        for b in range(len(items) // self.global_batch):
            yield from items[b * self.global_batch + lo: b * self.global_batch + hi]

    def __len__(self) -> int:
        return len(self.base) // self.global_batch * self.per_process


def wrap_model(net: nn.Module, ctx: DistContext, sync_batchnorm: bool = False) -> tuple[nn.Module, nn.Module]:
    """(the network, the module a training step calls): DistributedDataParallel over the processes.

    `sync_batchnorm` converts the BatchNorm layers to SyncBatchNorm first (batch statistics over
    the global batch; CUDA only, as PyTorch provides it). A single process gets `(net, net)`.
    """
    if not ctx.is_distributed:
        return net, net
    if sync_batchnorm:
        if ctx.device is None or ctx.device.type != "cuda":
            raise UserError("train.sync_batchnorm needs GPU processes (PyTorch's SyncBatchNorm runs on CUDA); "
                            "turn it off for CPU training")
        net = nn.SyncBatchNorm.convert_sync_batchnorm(net)
    from torch.nn.parallel import DistributedDataParallel

    ids = [ctx.device.index] if ctx.device is not None and ctx.device.type == "cuda" else None
    return net, DistributedDataParallel(net, device_ids=ids, output_device=ids[0] if ids else None)
