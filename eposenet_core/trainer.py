"""One training run: model, learned-weights loss, optimiser, schedule, data, validation and checkpoints.

``eposenet-train`` (:mod:`eposenet_core.commands.train`) builds a :class:`Trainer`
from its options; every epoch's shuffle and crops are seeded from (seed,
epoch), so a resumed run repeats exactly what an uninterrupted one would do.
"""
from __future__ import annotations

import argparse
import logging
import random
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
import torch
from tqdm import tqdm

from .checkpoint import BEST_NAME, LAST_NAME, save_checkpoint
from .datasets import PoseDataset
from .distributed import DistContext, shard_indices, synchronize_batch_norm
from .loss import LearnedWeightsLoss
from .model import EPoseNet, ModelConfig
from .model_io import load_model_state, model_state, resolve_device
from .preprocessing import Preprocessing
from .run_log import RunLog
from .schedule import learning_rate_factor
from .selection import CRITERION, Reference, selection_score, untrained_warning
from .training_frames import TrainingFrames
from .validation import Validator
from .weight_average import WeightAverage

LOG = logging.getLogger("eposenet.train")
# the share of each training sequence held out for validation when no other validation data is given
VALIDATION_FRACTION = 0.1


@dataclass
class Splits:
    """Training and validation datasets and a description of both."""

    train: PoseDataset
    val: PoseDataset


def default_head(group_order: int) -> str:
    """The roll-equivariant head wherever there is a rotation group: bench/roll_augmentation.py found
    no cost to it within the training roll range and a large gain beyond it."""
    return "equivariant" if group_order > 1 else "mlp"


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

    def __init__(self, args: argparse.Namespace, run_dir: Path, splits: Splits, dist_ctx: DistContext):
        self.args = args
        self.run_dir = run_dir
        self.splits = splits
        self.dist = dist_ctx
        self.device = resolve_device(args.device)
        if self.device.type == "cuda" and dist_ctx.enabled:
            self.device = torch.device("cuda", dist_ctx.local_rank)
        if args.batch_size % dist_ctx.world_size:
            raise ValueError(f"--batch-size {args.batch_size} (global) must be divisible by the "
                             f"{dist_ctx.world_size} processes")
        self.local_batch = args.batch_size // dist_ctx.world_size
        self.preprocessing = Preprocessing(args.image_size, args.crop_size)
        seed_everything(args.seed)
        self.config = ModelConfig(group_order=args.group_order, width=args.width, mlp_dims=tuple(args.mlp_dims),
                                  head=args.head, backbone=args.backbone, kernels=args.kernels,
                                  uncertainty=args.uncertainty)
        self.model = EPoseNet(self.config)
        if args.pretrained is not None and args.resume is None:
            self.model.backbone.load_pretrained(args.pretrained)
            LOG.info("backbone initialised from %s", args.pretrained)
        positions = splits.train.positions
        if args.standardize_positions:
            self.position_mean = positions.mean(axis=0)
            self.position_scale = np.maximum(positions.std(axis=0), 1e-2)
        else:
            self.position_mean, self.position_scale = np.zeros(3), np.ones(3)
        self.model.set_position_statistics(self.position_mean, self.position_scale)
        if dist_ctx.enabled and args.sync_bn:
            synchronize_batch_norm(self.model)
        self.model.to(self.device)
        # with --ema the average is what is validated, saved as "model" and exported
        self.average = WeightAverage(self.model, args.ema) if args.ema else None
        self.criterion = LearnedWeightsLoss(args.s_t, args.s_q, per_frame=args.uncertainty).to(self.device)
        self.objective: torch.nn.Module = PoseObjective(self.model, self.criterion)
        self.optimizer = torch.optim.Adam([*self.model.parameters(), *self.criterion.parameters()], lr=args.lr,
                                          betas=(0.9, 0.999), eps=1e-5, weight_decay=args.weight_decay)
        # A closed form of the epoch, reading --epochs when called: a resumed run whose --epochs grew
        # continues on the longer cosine from the epoch it reached instead of restarting.
        self.scheduler = torch.optim.lr_scheduler.LambdaLR(self.optimizer, self.lr_factor)
        cache = getattr(args, "cache_dir", None)
        LOG.info("caching %d training and %d validation frames at %s", len(splits.train), len(splits.val),
                 "the training resolution" if cache is None else cache)
        self.train_frames = TrainingFrames(splits.train, self.preprocessing, random_crop=True,
                                           roll_deg=args.roll_augment, cache_dir=cache, name=f"train-{dist_ctx.rank}")
        self.validator = Validator(splits.val, self.preprocessing, dist_ctx, max(self.local_batch, 32), cache)
        self.reference = Reference.between(splits.train, splits.val)
        LOG.info("best.ckpt: %s; mean-pose baseline %.3f m, %.1f deg", CRITERION, self.reference.position_m,
                 self.reference.orientation_deg)
        self.epoch = 0
        self.log = RunLog(run_dir)
        self.elapsed = 0.0
        self.elapsed_at_start = 0.0
        self.calibration: Optional[Dict[str, float]] = None  # fitted on each validation, saved with it

    def lr_factor(self, epoch: int) -> float:
        """Learning-rate multiplier of ``epoch`` under the run's current --epochs (see schedule.py)."""
        return learning_rate_factor(epoch, self.args.epochs, self.args.lr_schedule, self.args.warmup_epochs)

    # -- state ------------------------------------------------------------------------------------
    def payload(self) -> Dict[str, Any]:
        return {
            "model_config": self.config.to_dict(),
            "model": model_state(self.evaluated),
            **({} if self.average is None else {"training_model": model_state(self.model),
                                                "ema_steps": self.average.steps}),
            "loss": {k: v.detach().cpu() for k, v in self.criterion.state_dict().items()},
            "optimizer": self.optimizer.state_dict(),
            "scheduler": self.scheduler.state_dict(),
            "epoch": self.epoch,
            # absolute paths, so export finds the training data (for retrieval) from any working directory
            "args": {k: (str(v.resolve()) if isinstance(v, Path) else v) for k, v in vars(self.args).items()},
            "preprocessing": self.preprocessing.to_dict(),
            "data_summary": {"train": self.splits.train.summary(), "val": self.splits.val.summary()},
            "position_mean": [float(v) for v in self.position_mean],
            "position_scale": [float(v) for v in self.position_scale],
            "log": self.log.rows,
            "best": self.log.best,
            "elapsed": self.elapsed,
            "rng": {"torch": torch.get_rng_state()},
            "uncertainty_calibration": self.calibration,
            "selection": {"criterion": CRITERION, "reference": self.reference.to_dict()},
        }

    def wrap_for_processes(self) -> None:
        """Wrap the objective in DistributedDataParallel (after any restore, which replaces parameters)."""
        if self.dist.enabled:
            ids = [self.device.index] if self.device.type == "cuda" else None
            self.objective = torch.nn.parallel.DistributedDataParallel(PoseObjective(self.model, self.criterion),
                                                                       device_ids=ids)

    @property
    def evaluated(self) -> EPoseNet:
        """The model that is validated, checkpointed as ``model`` and exported: the EMA with --ema."""
        return self.model if self.average is None else self.average.module

    def restore(self, payload: Dict[str, Any]) -> None:
        load_model_state(self.model, payload.get("training_model", payload["model"]))
        if self.average is not None:
            load_model_state(self.average.module, payload["model"])
            self.average.restore_steps(payload["ema_steps"])
        self.criterion.load_state_dict(payload["loss"])
        self.optimizer.load_state_dict(payload["optimizer"])
        scheduler_state = payload["scheduler"]
        if "lr_lambdas" in scheduler_state:
            self.scheduler.load_state_dict(scheduler_state)
        else:  # a run saved with torch's CosineAnnealingLR: the closed form below takes over at its epoch
            self.scheduler.last_epoch = int(scheduler_state.get("last_epoch", payload["epoch"]))
        self.epoch = int(payload["epoch"])
        self.log = RunLog(self.run_dir, payload["log"], payload["best"])
        self.elapsed = float(payload["elapsed"])
        self.elapsed_at_start = self.elapsed
        self.calibration = payload.get("uncertainty_calibration")
        # the schedule may have changed with --epochs: the next epoch trains at its rate under it
        for group, base in zip(self.optimizer.param_groups, self.scheduler.base_lrs):
            group["lr"] = base * self.lr_factor(self.epoch)
        torch.set_rng_state(payload["rng"]["torch"])

    # -- loop -------------------------------------------------------------------------------------
    def shard(self, epoch: int) -> List[int]:
        """This process's training indices for ``epoch``: a shuffle shared by all ranks, interleaved."""
        return shard_indices(len(self.train_frames), self.dist.world_size, self.dist.rank, self.args.seed, epoch)

    def train_epoch(self) -> Dict[str, float]:
        args = self.args
        self.model.train()
        lr = self.optimizer.param_groups[0]["lr"]
        order = self.shard(self.epoch)
        crop_seed = epoch_seed(args.seed, self.epoch)
        batches = [[(crop_seed, int(i)) for i in order[k:k + self.local_batch]]
                   for k in range(0, len(order), self.local_batch)]
        loader = torch.utils.data.DataLoader(self.train_frames, batch_sampler=batches, num_workers=args.workers,
                                             pin_memory=self.device.type == "cuda")
        bar = tqdm(loader, desc=f"epoch {self.epoch + 1}/{args.epochs}", unit="batch", leave=False,
                   disable=args.quiet or not self.dist.is_main, file=sys.stderr, dynamic_ncols=True,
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
        payload = self.payload()
        save_checkpoint(self.run_dir / LAST_NAME, payload)
        if improved:
            save_checkpoint(self.run_dir / BEST_NAME, payload)
        self.log.write(final=self.epoch >= self.args.epochs)
        LOG.info("epoch %d/%d  loss %.3f  val median %.3f m %.2f deg  score %.3f  %.1f img/s%s", self.epoch,
                 self.args.epochs, row["train_loss"], row["val_median_position_m"], row["val_median_orientation_deg"],
                 row["val_score"], row["images_per_s"], "  (best)" if improved else "")

    def validation_due(self) -> bool:
        """Whether the epoch just trained validates and checkpoints: every --validate-every epochs, the last
        epoch, and the epoch that uses up the time budget (so a stopping run always leaves its last epoch)."""
        args = self.args
        spent = self.elapsed - self.elapsed_at_start
        due = (self.epoch % args.validate_every == 0 or self.epoch >= args.epochs
               or bool(args.time_budget and spent >= args.time_budget))
        return self.dist.broadcast(due)  # rank 0's clock decides, as for the budget itself

    def run(self) -> Dict[str, Any]:
        args = self.args
        while self.epoch < args.epochs:
            # rank 0 decides, so every process stops after the same epoch
            spent = self.elapsed - self.elapsed_at_start  # the budget is per invocation, so a resume continues
            if self.dist.broadcast(bool(args.time_budget and spent >= args.time_budget)):
                LOG.info("time budget of %.0f s reached after %d epochs", args.time_budget, self.epoch)
                break
            stale = self.log.epochs_without_improvement()
            if self.dist.broadcast(bool(args.plateau_patience and stale >= args.plateau_patience)):
                LOG.info("validation plateau: no improvement for %d epochs, stopping after %d", stale, self.epoch)
                break
            stats = self.train_epoch()
            self.epoch += 1
            self.elapsed += stats["epoch_seconds"]
            if not self.validation_due():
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
        """A warning when even the best checkpoint is barely better than answering the mean pose."""
        if self.log.best_index < 0:
            return
        best = self.log.rows[self.log.best_index]
        warning = untrained_warning(best["val_median_position_m"], best["val_median_orientation_deg"],
                                    self.reference)
        if warning:
            LOG.warning("best.ckpt (epoch %d): %s", best["epoch"], warning)
