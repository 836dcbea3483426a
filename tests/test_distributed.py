"""Training on several processes: 2 gloo processes follow the one-process run.

The network of the comparison has no batch statistics (GroupNorm instead of BatchNorm, a backbone
registered here): PyTorch's SyncBatchNorm runs on CUDA only, and per-process BatchNorm statistics
over half a batch differ from the whole batch's by design. Everything else is the real path: the
process group joined from torchrun's environment variables, DistributedDataParallel, the shards of
each global batch, the loss averaged over processes, rank 0's checkpoint, and a resume of it in one
process.
"""
from __future__ import annotations

import socket

import pytest
import torch
from torch import nn

from pifhands.errors import UserError
from pifhands.masking.mixing import WeightedSourceSampler
from pifhands.network.backbones import list_backbones, register_backbone
from pifhands.training.datasets import EpochSampler
from pifhands.training.distributed import DistContext, ShardSampler, per_process_batch
from pifhands.training.trainer import Trainer
from tests.test_train import tiny_config, toy_records

BACKBONE = "test-groupnorm-tiny"


class _GroupNormNet(nn.Module):
    """Three strided convolutions to stride 8 with GroupNorm: no statistics across the images of a batch."""

    def __init__(self) -> None:
        super().__init__()
        layers, c = [], 3
        for out in (8, 12, 16):
            layers += [nn.Conv2d(c, out, 3, stride=2, padding=1, bias=False), nn.GroupNorm(4, out), nn.ReLU()]
            c = out
        self.body = nn.Sequential(*layers)
        self.out_channels, self.stride = 16, 8

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.body(x)


if BACKBONE not in list_backbones():  # the spawned processes import this module again
    register_backbone(BACKBONE)(lambda pretrained=None: _GroupNormNet())


def _config(max_steps: int) -> dict:
    c = tiny_config(epochs=2, batch_size=4, val_images=0, max_steps=max_steps, log_every=1)
    c["network"]["backbone"] = BACKBONE
    # a constant rate: the plan would decay it to its floor over a budget of 2 steps, and the weights barely move
    c["optim"].update(warmup_steps=1, amp=False, clip_grad_norm=1.0, schedule="constant")
    c["augment"].update(crop_size=49)
    return c


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _worker(rank: int, world: int, port: int, out: str) -> None:
    """One torchrun-like process: the environment torchrun sets, then the library's own path."""
    import os

    from pifhands.training.distributed import init_from_env, shutdown

    torch.set_num_threads(1)
    env = {"RANK": str(rank), "WORLD_SIZE": str(world), "LOCAL_RANK": str(rank), "LOCAL_WORLD_SIZE": str(world),
           "MASTER_ADDR": "127.0.0.1", "MASTER_PORT": str(port)}
    os.environ.update(env)
    ctx = init_from_env("cpu")
    try:
        assert (ctx.rank, ctx.world_size, ctx.backend) == (rank, world, "gloo")
        Trainer(_config(max_steps=2), out, toy_records(8), progress=False, dist=ctx).run()
    finally:
        shutdown(ctx)


def _weights(path) -> dict[str, torch.Tensor]:
    return torch.load(path, map_location="cpu", weights_only=True)["state_dict"]


def _max_difference(a: dict, b: dict) -> float:
    assert a.keys() == b.keys()
    return max(float((a[k].double() - b[k].double()).abs().max()) for k in a if a[k].is_floating_point())


def test_two_gloo_processes_train_the_weights_of_one_process_and_resume_in_one(tmp_path):
    if not torch.distributed.is_available() or not torch.distributed.is_gloo_available():
        pytest.skip("torch.distributed with gloo is not available in this torch build")
    import torch.multiprocessing as mp

    torch.set_num_threads(1)
    records = toy_records(8)
    one, two = tmp_path / "one", tmp_path / "two"
    Trainer(_config(max_steps=2), one, records, progress=False).run()
    step2 = _weights(one / "last.pt")
    mp.spawn(_worker, args=(2, _free_port(), str(two)), nprocs=2, join=True)
    diff2 = _max_difference(step2, _weights(two / "last.pt"))
    moved = _max_difference(step2, Trainer(_config(1), tmp_path / "init", records, progress=False).net.state_dict())
    assert moved > 1e-3  # the steps changed the weights, so the comparison means something
    assert diff2 < 1e-5, diff2

    # the 2-process checkpoint resumed in one process continues as the one-process run does
    Trainer(_config(max_steps=4), one, records, resume=True, progress=False).run()
    Trainer(_config(max_steps=4), two, records, resume=True, progress=False).run()
    diff4 = _max_difference(_weights(one / "last.pt"), _weights(two / "last.pt"))
    assert diff4 < 1e-5, diff4
    print(f"max weight difference, 2 gloo processes vs 1: step 2 {diff2:.2e}, resumed to step 4 {diff4:.2e}")

    from pifhands.training.log import read_log

    logged = [r for r in read_log(two / "log.jsonl") if r["type"] == "train"]
    reference = [r for r in read_log(one / "log.jsonl") if r["type"] == "train"]
    assert [r["step"] for r in logged] == [1, 2, 3, 4]  # rank 0 alone wrote the log
    for a, b in zip(logged, reference):  # the loss of the global batch, averaged over the processes
        assert a["loss"]["total"] == pytest.approx(b["loss"]["total"], rel=1e-5)
        assert a["images_seen"] == b["images_seen"]


@pytest.mark.parametrize("world", [1, 2, 4])
def test_the_shards_of_each_global_batch_are_the_one_process_batch(world):
    per = per_process_batch(8, DistContext(world_size=world, backend="gloo"))
    for base in (lambda: EpochSampler(37, seed=3, epoch=1, start=8),
                 lambda: WeightedSourceSampler([20, 9], [0.3, 0.7], seed=3, epoch=1, start=8)):
        whole = list(base())[: len(base()) // 8 * 8]
        shards = [list(ShardSampler(base(), r, world, per)) for r in range(world)]
        assert all(len(s) == len(ShardSampler(base(), 0, world, per)) for s in shards)
        batches = [sum((s[b * per:(b + 1) * per] for s in shards), []) for b in range(len(whole) // 8)]
        assert sum(batches, []) == whole  # the same items, seeds and mixing, batch by batch


def test_a_global_batch_that_does_not_split_is_refused():
    with pytest.raises(UserError, match="multiple of 4"):
        per_process_batch(6, DistContext(world_size=4, backend="gloo"))
    assert per_process_batch(6, DistContext()) == 6


def test_mixed_precision_settings_and_the_process_environment(caplog):
    from pifhands.cli.main import build_parser
    from pifhands.cli.train import build_config
    from pifhands.training.distributed import init_from_env
    from pifhands.training.trainer import autocast_dtype

    cpu = torch.device("cpu")
    assert autocast_dtype(True, cpu) is None  # the default recipe's amp stays off on CPUs
    assert autocast_dtype(False, torch.device("cuda")) is None
    assert autocast_dtype(True, torch.device("cuda")) == torch.float16
    assert autocast_dtype("bf16", cpu) == torch.bfloat16
    assert autocast_dtype("fp16", cpu) is None and "float32" in caplog.text
    with pytest.raises(UserError, match="fp16 or bf16"):
        autocast_dtype("fp8", cpu)
    args = build_parser().parse_args(["train", "--out", "x", "--amp", "off", "--channels-last", "--max-steps", "3"])
    config = build_config(args)
    assert (config["optim"]["amp"], config["train"]["channels_last"], config["train"]["max_steps"]) == (False, True, 3)
    assert init_from_env("cpu", env={}) == DistContext()  # not under torchrun: one process, nothing joined
    assert init_from_env("cpu", env={"WORLD_SIZE": "1", "RANK": "0"}) == DistContext()
    with pytest.raises(UserError, match="MASTER_ADDR"):
        init_from_env("cpu", env={"WORLD_SIZE": "2", "RANK": "1"})
