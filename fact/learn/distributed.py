"""Training on several processes: `fact train --ddp` under torchrun (PyTorch DistributedDataParallel; gloo on
the CPU, nccl on GPUs, one process per device).

Every optimiser step takes one global batch, the very batch one process would take at that step (the same
shuffled order, fact.learn.train.train_loader), split among the processes; the losses' normalisers
(``global_normaliser``) and the batch norms' statistics (``GlobalBatchNorm1d``) are those of the whole global
batch, and a sample's augmentation depends on its index, not on the process that draws it. So N processes give
the weights one process gives with the same batch size, to float rounding. Dropout masks are drawn per process:
a network with dropout trains equivalently in distribution, not draw for draw.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.utils.data import Sampler

from fact.errors import FactError


def world() -> tuple[int, int]:
    """(rank, number of processes) of this training; (0, 1) outside a distributed run."""
    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def start(device: str) -> torch.device:
    """Join the process group torchrun describes (RANK, WORLD_SIZE, LOCAL_RANK, MASTER_ADDR/PORT) and return
    this process's device: its own GPU (nccl) where there are GPUs and ``device`` allows, else the CPU (gloo)."""
    missing = [k for k in ("RANK", "WORLD_SIZE", "LOCAL_RANK", "MASTER_ADDR", "MASTER_PORT") if k not in os.environ]
    if missing:
        raise FactError(f"--ddp runs under torchrun (missing {', '.join(missing)}): "
                        "torchrun --nproc_per_node N $(which fact) train CONFIG --ddp")  # fmt: skip
    local = int(os.environ["LOCAL_RANK"])
    gpu = device in ("auto", "cuda") and torch.cuda.is_available()
    if gpu:
        torch.cuda.set_device(local)
    dist.init_process_group("nccl" if gpu else "gloo")
    return torch.device("cuda", local) if gpu else torch.device("cpu")


def stop() -> None:
    """Leave the process group (at the end of a run, or when it fails)."""
    if dist.is_available() and dist.is_initialized():
        dist.destroy_process_group()


def barrier() -> None:
    if world()[1] > 1:
        dist.barrier()


def global_normaliser(local: torch.Tensor) -> torch.Tensor:
    """A loss's normaliser (its batch's sample count or weight sum) over the whole global batch, divided by the
    number of processes: each process's loss sum over it, averaged by DistributedDataParallel, is then the
    loss of the global batch. The local value itself in one process."""
    if world()[1] == 1:
        return local
    total = local.detach().to(_collective_device(), copy=True)
    dist.all_reduce(total)
    return (total / world()[1]).to(local.device)


def summed(values: Sequence[float]) -> list[float]:
    """Per-process tallies (counts, loss sums) summed over every process."""
    if world()[1] == 1:
        return list(values)
    t = torch.tensor(values, dtype=torch.float64, device=_collective_device())
    dist.all_reduce(t)
    return t.tolist()


def _collective_device() -> torch.device:
    """Where the process group's tensors must be: this process's GPU under nccl, the CPU under gloo."""
    return torch.device("cuda", torch.cuda.current_device()) if dist.get_backend() == "nccl" else torch.device("cpu")


class GlobalBatchNorm1d(nn.BatchNorm1d):
    """BatchNorm1d whose training statistics are those of the global batch (all processes' rows), through an
    all-reduce that gradients flow back through; in one process, or in eval mode, plain BatchNorm1d. Works with
    gloo on the CPU, which torch's SyncBatchNorm does not."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not self.training or world()[1] == 1:
            return super().forward(x)
        from torch.distributed._functional_collectives import all_reduce  # gradients flow back through it

        sums = all_reduce(torch.cat([x.sum(0), x.new_tensor([x.shape[0]])]), "sum", dist.group.WORLD)
        n = sums[-1].detach()
        mean = sums[:-1] / n
        var = all_reduce(((x - mean) ** 2).sum(0), "sum", dist.group.WORLD) / n
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked += 1
                m = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
                self.running_mean.mul_(1 - m).add_(m * mean.detach())
                self.running_var.mul_(1 - m).add_(m * var.detach() * n / max(float(n) - 1, 1.0))
        y = (x - mean) / torch.sqrt(var + self.eps)
        return y * self.weight + self.bias if self.affine else y


def with_global_batch_norms(model: nn.Module) -> nn.Module:
    """The model with every BatchNorm1d a GlobalBatchNorm1d (same parameters and buffers, same state dict)."""
    for module in model.modules():
        if type(module) is nn.BatchNorm1d:
            module.__class__ = GlobalBatchNorm1d
    return model


class GlobalBatchShares(Sampler[list[int]]):
    """This process's share of each global batch: the indices ``order`` yields, cut into global batches of
    ``batch_size`` as one process would take them, each cut into the processes' near-equal contiguous shares.
    A last global batch with fewer samples than processes is left out (some process would have none)."""

    def __init__(self, order: Sampler[int], batch_size: int, rank: int, size: int):
        if batch_size < size:
            raise FactError(f"batch_size {batch_size} is smaller than the {size} processes; each needs a share")
        self.order, self.batch_size, self.rank, self.size = order, batch_size, rank, size

    def __iter__(self) -> Iterator[list[int]]:
        idx = list(self.order)
        for a in range(0, len(idx), self.batch_size):
            batch = idx[a : a + self.batch_size]
            if len(batch) >= self.size:
                yield [int(i) for i in np.array_split(np.asarray(batch), self.size)[self.rank]]

    def __len__(self) -> int:
        n = len(self.order)
        full, rest = divmod(n, self.batch_size)
        return full + int(rest >= self.size)
