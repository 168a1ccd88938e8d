"""torch.distributed support for the trainer: process-group set-up, synchronised BatchNorm, gathering.

A run started by torchrun (WORLD_SIZE > 1 in the environment) joins a process
group: nccl on GPUs, gloo on CPU. A plain single-process run never touches
torch.distributed.

torch's SyncBatchNorm only runs on GPUs, and escnn's InnerBatchNorm hides
plain BatchNorm3d modules inside; :func:`synchronize_batch_norm` swaps those
for :class:`DistributedBatchNorm`, which all-reduces the batch statistics
with any backend, so every process normalises with the statistics of the
global batch.
"""
from __future__ import annotations

import datetime
import os
from dataclasses import dataclass
from typing import Any, Dict, List

import torch
import torch.distributed as dist
from torch.distributed.nn.functional import all_reduce as differentiable_all_reduce


@dataclass
class DistContext:
    """This process's place in the run: rank, world size and local rank (all 0/1/0 when alone)."""

    rank: int = 0
    world_size: int = 1
    local_rank: int = 0

    @property
    def is_main(self) -> bool:
        return self.rank == 0

    @property
    def enabled(self) -> bool:
        return self.world_size > 1

    @classmethod
    def from_environment(cls) -> "DistContext":
        """Read torchrun's RANK / WORLD_SIZE / LOCAL_RANK; absent means a single process."""
        world = int(os.environ.get("WORLD_SIZE", "1"))
        return cls(int(os.environ.get("RANK", "0")), world, int(os.environ.get("LOCAL_RANK", "0")))

    def initialise(self, device: torch.device, timeout_s: float) -> None:
        """Join the process group (nccl for CUDA devices, gloo otherwise).

        On CUDA each process first selects the GPU of its local rank and binds the group to it, so the
        object collectives (broadcast, gather) do not all land on cuda:0.
        """
        if not self.enabled or dist.is_initialized():
            return
        options: Dict[str, Any] = {}
        if device.type == "cuda":
            torch.cuda.set_device(self.local_rank)
            options["device_id"] = torch.device("cuda", self.local_rank)
        backend = "nccl" if device.type == "cuda" else "gloo"
        dist.init_process_group(backend=backend, timeout=datetime.timedelta(seconds=timeout_s), **options)

    def barrier(self) -> None:
        if self.enabled:
            dist.barrier()

    def wrap(self, module: torch.nn.Module, device: torch.device) -> torch.nn.Module:
        """``module`` in DistributedDataParallel under torchrun (gradients averaged over the processes), else
        itself."""
        if not self.enabled:
            return module
        ids = [device.index] if device.type == "cuda" else None
        return torch.nn.parallel.DistributedDataParallel(module, device_ids=ids)

    def broadcast(self, value: Any) -> Any:
        """Rank 0's ``value`` on every rank."""
        if not self.enabled:
            return value
        box = [value]
        dist.broadcast_object_list(box, src=0)
        return box[0]

    def gather(self, value: Any) -> List[Any]:
        """Every rank's ``value``, in rank order, on every rank."""
        if not self.enabled:
            return [value]
        out: List[Any] = [None] * self.world_size
        dist.all_gather_object(out, value)
        return out

    def close(self) -> None:
        if self.enabled and dist.is_initialized():
            dist.destroy_process_group()


def shard_indices(n: int, world_size: int, rank: int, seed: int, epoch: int) -> List[int]:
    """Rank ``rank``'s training indices in ``epoch``: one shuffle shared by all ranks, dealt out in turn.

    The first ``b`` indices of every rank together are the first ``world_size * b``
    of the shuffle, so a global batch holds the same frames whatever the process count.
    """
    # torch seeds the shuffle with seed + epoch; spreading the seeds apart keeps seed s + 1 at epoch e
    # from shuffling exactly like seed s at epoch e + 1, so seed studies stay independent.
    sampler = torch.utils.data.DistributedSampler(range(n), world_size, rank, shuffle=True, seed=seed * 1_000_003)
    sampler.set_epoch(epoch)
    return list(sampler)


class DistributedBatchNorm(torch.nn.modules.batchnorm._BatchNorm):
    """BatchNorm over any N-D input whose training statistics cover the batches of all processes.

    Same parameters and buffers as torch's BatchNorm, so state dicts move freely
    between synchronised and plain models. Outside a process group it is plain BatchNorm.
    """

    def _check_input_dim(self, input: torch.Tensor) -> None:
        if input.dim() < 2:
            raise ValueError(f"expected at least 2-D input, got {input.dim()}-D")

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        if not (self.training and dist.is_available() and dist.is_initialized() and dist.get_world_size() > 1):
            return super().forward(x)
        dims = [0] + list(range(2, x.dim()))
        count = torch.tensor([x.numel() / x.shape[1]], dtype=x.dtype, device=x.device)
        moments = torch.cat([x.sum(dim=dims), (x * x).sum(dim=dims), count])
        moments = differentiable_all_reduce(moments)
        c = x.shape[1]
        n = moments[-1]
        mean = moments[:c] / n
        var = (moments[c:2 * c] / n - mean * mean).clamp_min(0.0)
        if self.track_running_stats:
            with torch.no_grad():
                self.num_batches_tracked.add_(1)
                momentum = self.momentum if self.momentum is not None else 1.0 / float(self.num_batches_tracked)
                self.running_mean.mul_(1 - momentum).add_(momentum * mean.detach())
                unbiased = var.detach() * n / (n - 1).clamp_min(1.0)
                self.running_var.mul_(1 - momentum).add_(momentum * unbiased)
        shape = [1, c] + [1] * (x.dim() - 2)
        y = (x - mean.view(shape)) / torch.sqrt(var.view(shape) + self.eps)
        if self.affine:
            y = y * self.weight.view(shape) + self.bias.view(shape)
        return y


def synchronize_batch_norm(module: torch.nn.Module) -> int:
    """Replace every torch BatchNorm inside ``module`` (escnn's included) by DistributedBatchNorm.

    Returns the number of layers replaced.
    """
    replaced = 0
    for name, child in list(module.named_children()):
        if isinstance(child, torch.nn.modules.batchnorm._BatchNorm) and not isinstance(child, DistributedBatchNorm):
            new = DistributedBatchNorm(child.num_features, child.eps, child.momentum, child.affine,
                                       child.track_running_stats)
            new.load_state_dict(child.state_dict())
            new.to(next(iter(child.state_dict().values())).device if child.state_dict() else "cpu")
            setattr(module, name, new)
            replaced += 1
        else:
            replaced += synchronize_batch_norm(child)
    return replaced
