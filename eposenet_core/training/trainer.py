"""One training run: model, learned-weights loss, optimiser, schedule, data, validation and checkpoints.

``eposenet-train`` (:mod:`eposenet_core.commands.train`) builds a :class:`Trainer`
from its options; every epoch's shuffle and crops are seeded from (seed,
epoch), so a resumed run repeats exactly what an uninterrupted one would do.
"""
from __future__ import annotations

import logging
import math
import random
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
import torch
from tqdm import tqdm

from ..runtime.checkpoint import BEST_NAME, LAST_NAME, save_checkpoint
from ..data.datasets import PoseDataset
from .config import TrainConfig
from .distributed import DistContext, shard_indices, synchronize_batch_norm
from .loss import LearnedWeightsLoss
from ..models.epose_net import EPoseNet, ModelConfig
from ..runtime.model_files import resolve_device
from ..runtime.preprocessing import Preprocessing
from .run_log import RunLog
from .run_state import checkpoint_payload
from .schedule import learning_rate_factor, with_length
from .stopping import StopRules
from .selection import CRITERION, Reference, selection_score, untrained_warning
from ..data.training_frames import TrainingFrames
from .validation import Validator
from .weight_average import WeightAverage

LOG = logging.getLogger("eposenet.train")
# the share of each training sequence held out for validation when no other validation data is given
VALIDATION_FRACTION = 0.1


@dataclass
class Splits:
    """Training and validation datasets, and the calibration frames when the run holds some out."""

    train: PoseDataset
    val: PoseDataset
    calibration: Optional[PoseDataset] = None

    @property
    def calibrating(self) -> PoseDataset:
        """The frames every sigma calibration is fitted on: the calibration split, else the validation frames."""
        return self.val if self.calibration is None else self.calibration


def default_head(group_order: int) -> str:
    """The roll-equivariant head wherever there is a rotation group: bench/roll_augmentation.py found
    no cost to it within the training roll range and a large gain beyond it."""
    return "equivariant" if group_order > 1 else "mlp"


def default_phase_jitter(head: str, group_order: int) -> float:
    """Half the group's step, 180/N deg, for the equivariant head (0 for the mlp head): the widest gap between
    the rotations the head follows exactly. bench/retrieval.py found it halving the default model's
    seed-to-seed spread (docs/model.md#phase-jitter)."""
    return 180.0 / group_order if head == "equivariant" else 0.0


def default_kernels(group_order: int, backbone: str = "escnn") -> str:
    """escnn's e2wrn choice, 5x5 block convolutions, where the group turns by less than 90 deg (N > 4), else
    ResNet18's 3x3 (torchvision's ResNet18 has its own, recorded as 3x3): bench/short_run.py and
    bench/train_synthetic.py found the 5x5 kernels learning orientation and position faster at N=8, at a higher
    training and inference cost (docs/model.md#kernels)."""
    return "e2wrn" if backbone == "escnn" and group_order > 4 else "resnet"


def default_workers(device: torch.device) -> int:
    """DataLoader workers when --workers is not given: decoding happens once, into the frame cache, and
    workers only crop and batch; two keep a GPU fed, while on the CPU they take cores from training."""
    return 2 if device.type == "cuda" else 0


def seed_everything(seed: int) -> None:
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)


def epoch_seed(seed: int, epoch: int) -> int:
    """The seed of one epoch's shuffle and crops: the same epoch always shuffles and crops alike."""
    return int(seed) * 100_003 + int(epoch)


class PoseObjective(torch.nn.Module):
    """Model and learned-weights loss as one module, so DistributedDataParallel averages both."""

    def __init__(self, model: EPoseNet, criterion: LearnedWeightsLoss):
        super().__init__()
        self.model = model
        self.criterion = criterion

    def forward(self, images: torch.Tensor, positions: torch.Tensor, quaternions: torch.Tensor):
        outputs = self.model(images)
        return self.criterion(outputs[0], outputs[1], positions, quaternions, *outputs[2:])


class Trainer:
    """One training run: model, loss, optimiser, scheduler, data and the run folder.

    Under torchrun every process builds the same Trainer; ``--batch-size`` is
    the global batch, split evenly over the processes, and only rank 0 writes.
    """

    def __init__(self, config: TrainConfig, run_dir: Path, splits: Splits, dist_ctx: DistContext):
        config = with_length(config, len(splits.train))
        self.config = config
        self.run_dir = run_dir
        self.splits = splits
        self.dist = dist_ctx
        self.device = resolve_device(config.device)
        if self.device.type == "cuda" and dist_ctx.enabled:
            self.device = torch.device("cuda", dist_ctx.local_rank)
        if config.batch_size % dist_ctx.world_size:
            raise ValueError(f"--batch-size {config.batch_size} (global) must be divisible by the "
                             f"{dist_ctx.world_size} processes")
        self.local_batch = config.batch_size // dist_ctx.world_size
        self.workers = default_workers(self.device) if config.workers is None else config.workers
        self.preprocessing = Preprocessing(config.image_size, config.crop_size)
        seed_everything(config.seed)
        self.model_config = ModelConfig(group_order=config.group_order, width=config.width, mlp_dims=config.mlp_dims,
                                        head=config.head, backbone=config.backbone, kernels=config.kernels,
                                        uncertainty=config.uncertainty)
        self.model = EPoseNet(self.model_config)
        if config.phase_jitter:
            self.model.head.phase_jitter = math.radians(config.phase_jitter)
        if config.pretrained is not None and config.resume is None:
            self.model.backbone.load_pretrained(config.pretrained)
            LOG.info("backbone initialised from %s", config.pretrained)
        positions = splits.train.positions
        if config.standardize_positions:
            self.position_mean = positions.mean(axis=0)
            self.position_scale = np.maximum(positions.std(axis=0), 1e-2)
        else:
            self.position_mean, self.position_scale = np.zeros(3), np.ones(3)
        self.model.set_position_statistics(self.position_mean, self.position_scale)
        self.model.head.initial_log_scales(config.s_t, config.s_q)
        if dist_ctx.enabled and config.sync_bn:
            synchronize_batch_norm(self.model)
        self.model.to(self.device)
        # with --ema the average is what is validated, saved as "model" and exported
        self.average = WeightAverage(self.model, config.ema) if config.ema else None
        self.criterion = LearnedWeightsLoss(config.s_t, config.s_q, per_frame=config.uncertainty,
                                            likelihood=config.likelihood).to(self.device)
        self.objective: torch.nn.Module = PoseObjective(self.model, self.criterion)
        self.optimizer = torch.optim.Adam([*self.model.parameters(), *self.criterion.parameters()], lr=config.lr,
                                          betas=(0.9, 0.999), eps=1e-5, weight_decay=config.weight_decay)
        # A closed form of the epoch, reading --epochs when called: a resumed run whose --epochs grew
        # continues on the longer cosine from the epoch it reached instead of restarting.
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, self.lr_factor)
        cache = config.cache_dir
        LOG.info("caching %d training and %d validation frames at %s", len(splits.train), len(splits.val),
                 "the training resolution" if cache is None else cache)
        self.train_frames = TrainingFrames(splits.train, self.preprocessing, random_crop=True,
                                           roll_deg=config.roll_augment, cache_dir=cache, name=f"train-{dist_ctx.rank}",
                                           colour_jitter=config.colour_jitter, light_jitter=config.light_jitter)
        self.validator = Validator(splits.val, self.preprocessing, dist_ctx, max(self.local_batch, 32), cache,
                                   config.calibration, splits.calibration if config.uncertainty else None)
        self.reference = Reference.between(splits.train, splits.val)
        LOG.info("best.ckpt: %s; mean-pose baseline %.3f m, %.1f deg", CRITERION, self.reference.position_m,
                 self.reference.orientation_deg)
        self.epoch = 0
        self.log = RunLog(run_dir)
        self.elapsed = 0.0
        self.elapsed_at_start = 0.0
        self.calibration: Optional[Dict[str, float]] = None  # fitted on each validation, saved with it

    def lr_factor(self, epoch: int) -> float:
        """Learning-rate multiplier of ``epoch`` under the run's current --epochs (see training/schedule.py)."""
        return learning_rate_factor(epoch, self.config.epochs, self.config.lr_schedule, self.config.warmup_epochs)

    # -- state ------------------------------------------------------------------------------------
    def wrap_for_processes(self) -> None:
        """Wrap the objective for torchrun (after any restore, which replaces parameters)."""
        self.objective = self.dist.wrap(PoseObjective(self.model, self.criterion), self.device)

    @property
    def evaluated(self) -> EPoseNet:
        """The model that is validated, checkpointed as ``model`` and exported: the EMA with --ema."""
        return self.model if self.average is None else self.average.module

    # -- loop -------------------------------------------------------------------------------------
    def shard(self, epoch: int) -> List[int]:
        """This process's training indices for ``epoch``: a shuffle shared by all ranks, interleaved."""
        return shard_indices(len(self.train_frames), self.dist.world_size, self.dist.rank, self.config.seed, epoch)

    def train_epoch(self) -> Dict[str, float]:
        config = self.config
        self.model.train()
        lr = self.optimizer.param_groups[0]["lr"]
        order = self.shard(self.epoch)
        crop_seed = epoch_seed(config.seed, self.epoch)
        batches = [[(crop_seed, int(i)) for i in order[k:k + self.local_batch]]
                   for k in range(0, len(order), self.local_batch)]
        loader = torch.utils.data.DataLoader(self.train_frames, batch_sampler=batches, num_workers=self.workers,
                                             pin_memory=self.device.type == "cuda")
        bar = tqdm(loader, desc=f"epoch {self.epoch + 1}/{config.epochs}", unit="batch", leave=False,
                   disable=config.quiet or not self.dist.is_main, file=sys.stderr, dynamic_ncols=True,
                   mininterval=0.1 if sys.stderr.isatty() else 5.0)  # logs get a line every 5 s, not every batch
        totals = {"loss": 0.0, "position": 0.0, "orientation": 0.0}
        seen, start = 0, time.perf_counter()
        for images, positions, quats in bar:
            images = images.to(self.device, non_blocking=True)
            positions = positions.to(self.device, non_blocking=True)
            quats = quats.to(self.device, non_blocking=True)
            loss, loss_t, loss_q = self.objective(images, positions, quats)
            if not torch.isfinite(loss):
                raise FloatingPointError(f"loss became {loss.item()} in epoch {self.epoch + 1}; "
                                         f"the last good checkpoint is {self.run_dir / LAST_NAME}")
            self.optimizer.zero_grad(set_to_none=True)
            loss.backward()
            self.optimizer.step()
            if self.average is not None:
                self.average.update(self.model)
            n = len(images)
            seen += n
            totals["loss"] += loss.item() * n
            totals["position"] += loss_t.item() * n
            totals["orientation"] += loss_q.item() * n
            rate = seen * self.dist.world_size / max(time.perf_counter() - start, 1e-9)
            bar.set_postfix(loss=f"{loss.item():.3f}", img_s=f"{rate:.1f}", refresh=False)
        bar.close()
        self.scheduler.step()
        duration = time.perf_counter() - start
        return {"lr": lr, "train_loss": totals["loss"] / seen, "train_position_loss": totals["position"] / seen,
                "train_orientation_loss": totals["orientation"] / seen,
                "images_per_s": seen * self.dist.world_size / max(duration, 1e-9), "epoch_seconds": duration}

    def record_epoch(self, stats: Dict[str, float]) -> None:
        """Log row, checkpoints (last, and best when the validation score improves), files."""
        row = {"epoch": self.epoch,
               "s_t": float(self.criterion.s_t.detach()), "s_q": float(self.criterion.s_q.detach()), **stats,
               "val_score": selection_score(stats["val_median_position_m"], stats["val_median_orientation_deg"],
                                            self.reference)}
        improved = self.log.add(row)
        payload = checkpoint_payload(self)
        save_checkpoint(self.run_dir / LAST_NAME, payload)
        if improved:
            save_checkpoint(self.run_dir / BEST_NAME, payload)
        self.log.write(final=self.epoch >= self.config.epochs)
        LOG.info("epoch %d/%d  loss %.3f  val median %.3f m %.2f deg  score %.3f  %.1f img/s%s", self.epoch,
                 self.config.epochs, row["train_loss"], row["val_median_position_m"], row["val_median_orientation_deg"],
                 row["val_score"], row["images_per_s"], "  (best)" if improved else "")

    def run(self) -> Dict[str, Any]:
        rules = StopRules(self.config)
        while self.epoch < self.config.epochs:
            # rank 0's clock and log decide (broadcast), so every process stops after the same epoch
            reason = self.dist.broadcast(rules.stop_reason(self.epoch, self.elapsed - self.elapsed_at_start,
                                                           self.log.epochs_without_improvement()))
            if reason is not None:
                LOG.info("%s", reason)
                break
            stats = self.train_epoch()
            self.epoch += 1
            self.elapsed += stats["epoch_seconds"]
            if not self.dist.broadcast(rules.validation_due(self.epoch, self.elapsed - self.elapsed_at_start)):
                continue
            val_stats, self.calibration = self.validator(self.evaluated, self.device)
            stats.update(val_stats)
            if self.dist.is_main:
                self.record_epoch(stats)
            self.dist.barrier()
        if self.dist.is_main:
            self.log.write(final=True)  # a stop by budget or plateau still leaves the final curves
            self.warn_if_untrained()
        return self.log.rows[-1] if self.log.rows else {}

    def warn_if_untrained(self) -> None:
        """A warning when the final checkpoint (what a run folder means) is barely better than answering the
        mean pose."""
        final = self.log.rows[-1] if self.log.rows else {}
        if "val_median_position_m" not in final:
            return
        warning = untrained_warning(final["val_median_position_m"], final["val_median_orientation_deg"],
                                    self.reference)
        if warning:
            LOG.warning("%s (epoch %d): %s", LAST_NAME, final["epoch"], warning)
