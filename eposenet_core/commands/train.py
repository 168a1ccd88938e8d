"""``eposenet-train [DATA] --out RUN_DIR``: train E-PoseNet on posed images.

DATA is a 7-Scenes scene, a Cambridge Landmarks scene or a rosbag2 MCAP bag,
detected from what is there; without DATA the built-in synthetic scene is
used. Every ``--validate-every`` epochs (default: each epoch) the run
validates and writes an atomic ``last.ckpt`` (and ``best.ckpt`` when the
validation score of both errors improves, see :mod:`eposenet_core.training.selection`)
and the log files.
``--resume RUN_DIR`` continues a killed run from its last checkpoint: every
epoch's shuffle and crops are seeded from (seed, epoch), so a resumed run
repeats exactly what the uninterrupted one would have done.
"""
from __future__ import annotations

import argparse
import logging
import sys
from pathlib import Path
from typing import Any, Dict, List, Optional

import numpy as np
import torch

from ..models.backbone import KERNELS
from ..runtime.checkpoint import LAST_NAME, load_checkpoint
from .common import add_dataset_arguments, dataset_options, run_cli
from ..data.datasets import open_dataset
from ..data.photometric import DEFAULT_LIGHT_JITTER
from ..data.datasets.base import (CALIBRATION_FRAMES, CALIBRATION_SHARE, MIN_CALIBRATION_FRAMES, VALIDATION_SPLITS,
                                  SubsetDataset, calibration_split, default_calibration_frames, held_out_split)
from ..runtime.devices import DEVICE_HELP
from ..training.distributed import DistContext
from ..models.heads import HEADS
from ..models.epose_net import BACKBONES
from ..runtime.model_files import resolve_device
from ..runtime.preprocessing import is_exact_size, nearest_exact_sizes
from ..runtime.uncertainty import CALIBRATIONS, calibration_warning
from ..training.schedule import DEFAULT_STEPS, MIN_DEFAULT_EPOCHS, SCHEDULES
from ..training.config import TrainConfig
from ..training.loss import INITIAL_S_Q, INITIAL_S_T, LIKELIHOODS
from ..training.run_state import restore_from
from ..training.trainer import (VALIDATION_FRACTION, Splits, Trainer, default_head, default_kernels,
                                default_phase_jitter)

LOG = logging.getLogger("eposenet.train")


def build_parser() -> argparse.ArgumentParser:
    # no abbreviations: --resume tells given options from stored ones by their full spelling
    parser = argparse.ArgumentParser(prog="eposenet-train", description=__doc__.split("\n\n")[0],
                                     formatter_class=argparse.ArgumentDefaultsHelpFormatter, allow_abbrev=False)
    parser.add_argument("data", nargs="?", type=Path, help="dataset path; omit for the synthetic scene")
    parser.add_argument("--out", type=Path, help="run folder for checkpoints and logs")
    parser.add_argument("--resume", type=Path, metavar="RUN_DIR", help="continue the run in RUN_DIR")
    parser.add_argument("--val-data", type=Path, help="validation data, whose training split validates (default: "
                        "frames held out of the training data, see --val-split; a test split is never used)")
    parser.add_argument("--val-fraction", type=float, default=VALIDATION_FRACTION,
                        help="share of the training frames held out for validation when no --val-data")
    parser.add_argument("--val-split", choices=VALIDATION_SPLITS, default="auto",
                        help="how validation frames are held out: 'sequence' holds out whole recordings (the "
                        "last ones), as a new route differs from the training ones; 'tail' the last "
                        "--val-fraction of each recording; 'segments' --val-fraction of each recording "
                        "as 6 runs spread over it, the frames beside each run kept out of training; 'auto' "
                        "is 'sequence' for data of 3 or more recordings, else 'tail'")
    parser.add_argument("--calibration-frames", type=int, metavar="N",
                        help="frames held out for calibrating sigma alone, apart from those that choose best.ckpt "
                        "and fit the export's fusion: the tail of each recording of the validation data with "
                        "--val-data, else of the training frames the validation split leaves; 0: calibrate on the "
                        f"validation frames (default: {CALIBRATION_FRAMES} where the data allows, at most "
                        f"{CALIBRATION_SHARE['training']:.0%} of the training frames, none below "
                        f"{MIN_CALIBRATION_FRAMES}; docs/training.md)")
    parser.add_argument("--train-fraction", type=float, default=1.0,
                        help="train on this fraction of the training frames, evenly spaced through the sequence")
    parser.add_argument("--epochs", type=int, help=f"passes over the training frames (default: enough for "
                        f"{DEFAULT_STEPS} optimiser steps and at least {MIN_DEFAULT_EPOCHS}, so a few hundred frames "
                        "train as long as a few thousand; see docs/training.md)")
    parser.add_argument("--batch-size", type=int, default=32)
    parser.add_argument("--lr", type=float, default=1e-3,
                        help="Adam learning rate (the paper's 1e-4 needs its thousands of epochs; see docs)")
    parser.add_argument("--lr-schedule", choices=SCHEDULES, default="cosine",
                        help="'cosine' decays the rate to 0 at --epochs, so the last epochs settle")
    parser.add_argument("--warmup-epochs", type=int, default=0, metavar="EPOCHS",
                        help="raise the learning rate linearly over this many epochs before the schedule")
    parser.add_argument("--weight-decay", type=float, default=0.0)
    parser.add_argument("--ema", type=float, default=0.0, metavar="DECAY",
                        help="validate, checkpoint and export an exponential moving average of the weights with "
                        "this decay per optimiser step, e.g. 0.99 (0: off, the raw weights)")
    parser.add_argument("--image-size", type=int, default=256, help="shorter image side after resizing")
    parser.add_argument("--crop-size", type=int, default=225,
                        help="square crop fed to the network; 1 mod 32 (33, 65, ..., 225) keeps the "
                        "C_N model exactly equivariant to 90-degree rotations")
    parser.add_argument("--group-order", type=int, default=8, help="rotation group order N of the escnn "
                        "backbone; 1 = escnn's classical basis (resnet18 has no group: 1)")
    parser.add_argument("--backbone", choices=BACKBONES, default="escnn",
                        help="'escnn': the C_N-equivariant ResNet18; 'resnet18': torchvision's ResNet18 "
                        "(plain Conv2d, full kernels), the classical baseline a user would pick")
    parser.add_argument("--kernels", choices=KERNELS,
                        help="escnn block convolutions: 'resnet' 3x3, or 'e2wrn' (escnn's examples/e2wrn.py: "
                        "5x5 for N > 4, sigma=None, frequencies_cutoff 3r), which learns faster at N=8 and costs "
                        "more per frame on the robot (default: e2wrn for N > 4, resnet otherwise; docs/model.md)")
    parser.add_argument("--pretrained", type=Path, metavar="FILE",
                        help="with --backbone resnet18 (width 1): start from this ImageNet ResNet18 state dict "
                        "(torchvision's keys; nothing is downloaded)")
    parser.add_argument("--width", type=float, default=1.0, help="channel width multiplier of the ResNet18")
    parser.add_argument("--mlp-dims", type=int, nargs=2, default=[1024, 2048], metavar=("D1", "D2"))
    parser.add_argument("--head", choices=HEADS,
                        help="pose head: 'equivariant' keeps the position invariant and rolls the orientation "
                        "with the image (N >= 2); 'mlp' is the paper's, which mixes the orientation channels "
                        "(default: equivariant for N >= 2, mlp for N=1; see bench/RESULTS.md)")
    parser.add_argument("--roll-augment", type=float, default=0.0, metavar="DEG",
                        help="rotate each training crop by a random angle within +/-DEG about its centre "
                        "and roll its ground-truth orientation to match (0: off)")
    parser.add_argument("--phase-jitter", type=float, metavar="DEG",
                        help="turn the equivariant head's roll phase by a random angle within +/-DEG for every "
                        "training frame, so the position it learns does not depend on a phase a few degrees off "
                        "(default: 180/N for the equivariant head, 0 for the mlp head; docs/model.md)")
    parser.add_argument("--colour-jitter", type=float, default=0.0, metavar="S",
                        help="jitter each training crop's brightness, contrast and saturation by a factor within "
                        "1 +/- S and its hue by up to S x 90 deg (0: off; docs/training.md)")
    parser.add_argument("--light-jitter", type=float, default=DEFAULT_LIGHT_JITTER, metavar="S",
                        help="relight each training crop: a gain field smooth across it (log-gains drawn within "
                        "+/-S) and a warmer or cooler tint, at its mean level (default %(default)s, 0: off; "
                        "docs/training.md#light-jitter)")
    parser.add_argument("--uncertainty", action="store_true",
                        help="predict per-frame (s_t, s_q) and train them with the per-frame learned-weights loss; "
                        "each checkpoint calibrates them on the validation split into per-frame standard "
                        "deviations, which the node publishes as the pose covariance")
    parser.add_argument("--calibration", choices=CALIBRATIONS, default="conformal",
                        help="with --uncertainty: how the validation frames calibrate sigma; 'conformal' puts 95%% "
                        "of them inside the 95%% ball (the level a Mahalanobis gate uses, docs/node.md), 'ml' "
                        "fits a Gaussian by maximum likelihood")
    parser.add_argument("--likelihood", choices=LIKELIHOODS, default=LIKELIHOODS[0],
                        help="the form of the learned-weights loss's terms: 'laplace' (L exp(-s) + s, the paper's) "
                        "or 'gaussian' (0.5 (L exp(-s))^2 + s, lighter tails); with --uncertainty it is the "
                        "per-frame likelihood the scales are fitted by")
    parser.add_argument("--s-t", type=float, default=INITIAL_S_T, help="initial learned position weight st "
                        "(with --uncertainty: the per-frame log-scales' starting value)")
    parser.add_argument("--s-q", type=float, default=INITIAL_S_Q, help="initial learned orientation weight sq "
                        "(the paper's -3 fits mostly orientation in a run of the default length; see docs)")
    parser.add_argument("--no-standardize-positions", dest="standardize_positions", action="store_false",
                        help="regress raw world positions instead of positions standardised by the training set")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--device", default="auto", help=DEVICE_HELP)
    parser.add_argument("--num-threads", type=int, default=0, help="torch CPU threads (0: torch's default)")
    parser.add_argument("--time-budget", type=float, default=0.0, metavar="SECONDS",
                        help="stop after the epoch during which this much training time has passed (0: no limit)")
    parser.add_argument("--plateau-patience", type=int, default=0, metavar="EPOCHS",
                        help="stop once the validation score (both errors, see docs/training.md) has not improved "
                        "for this many epochs (0: train all --epochs)")
    parser.add_argument("--validate-every", type=int, default=1, metavar="EPOCHS",
                        help="validate, log and checkpoint every this many epochs, and after the last one (raise it "
                        "for tiny training sets, whose epochs are a step or two, so validation does not dominate)")
    parser.add_argument("--quiet", action="store_true", help="no progress bar")
    parser.add_argument("--workers", type=int,
                        help="DataLoader worker processes that crop and batch the cached frames (default: 2 on a "
                        "GPU, which they keep fed; 0, in the training process, on the CPU, where they would only "
                        "compete with training for the cores: bench/loader_workers.py)")
    parser.add_argument("--cache-dir", type=Path, help="folder for the decoded-frame cache (default: a "
                        "temporary folder, removed at the end)")
    parser.add_argument("--no-sync-bn", dest="sync_bn", action="store_false",
                        help="under torchrun: keep per-process BatchNorm statistics instead of global-batch ones")
    parser.add_argument("--dist-timeout", type=float, default=600.0, metavar="SECONDS",
                        help="under torchrun: give up on a collective that waits longer than this")
    add_dataset_arguments(parser)
    return parser


def load_splits(args: TrainConfig) -> Splits:
    """Training data, validation data (``--val-data``, or frames held out of the training split) and the
    calibration frames (held out of the validation data with ``--val-data``, else of the training frames)."""
    options = dataset_options(args)
    train = open_dataset(args.data, "train", options)
    calibration = None
    if args.val_data is not None:
        val = open_dataset(args.val_data, "train", options)
        frames = calibration_count(args, len(val), "validation")
        if frames:
            val, calibration = calibration_split(val, frames)
    else:
        train, val = held_out_split(train, args.val_fraction, args.val_split)
        frames = calibration_count(args, len(train), "training")
        if frames:
            train, calibration = calibration_split(train, frames)
    if args.train_fraction < 1.0:
        keep = max(1, int(round(len(train) * args.train_fraction)))
        train = SubsetDataset(train, np.unique(np.linspace(0, len(train) - 1, keep).round().astype(np.int64)))
    if len(train) == 0 or len(val) == 0:
        raise ValueError("training and validation data must each hold at least one frame")
    return Splits(train, val, calibration)


def calibration_count(args: TrainConfig, frames: int, source: str) -> int:
    """The calibration split's size: ``--calibration-frames``, or the default for ``frames`` frames of
    ``source``."""
    if args.calibration_frames is None:
        return default_calibration_frames(frames, source)
    return args.calibration_frames


def validate_args(args: TrainConfig) -> None:
    for name in ("epochs", "batch_size", "image_size", "crop_size", "group_order", "validate_every"):
        if getattr(args, name) is not None and getattr(args, name) < 1:
            raise ValueError(f"--{name.replace('_', '-')} must be >= 1")
    if args.calibration_frames is not None and args.calibration_frames < 0:
        raise ValueError("--calibration-frames must be >= 0 (0: calibrate on the validation frames)")
    if args.warmup_epochs < 0:
        raise ValueError("--warmup-epochs must be >= 0")
    if not 0 <= args.ema < 1:
        raise ValueError("--ema must be in [0, 1) (0: off)")
    if args.lr <= 0 or args.width <= 0:
        raise ValueError("--lr and --width must be > 0")
    if not 0 < args.train_fraction <= 1:
        raise ValueError("--train-fraction must be in (0, 1]")
    if not 0 < args.val_fraction < 1:
        raise ValueError("--val-fraction must be in (0, 1)")
    if args.workers is not None and args.workers < 0:
        raise ValueError("--workers must be >= 0")
    if args.head == "equivariant" and args.group_order < 2:
        raise ValueError("--head equivariant needs --group-order >= 2 (N=1 has no rotation for the pose to follow)")
    if not 0 <= args.roll_augment <= 180:
        raise ValueError("--roll-augment must be in [0, 180] degrees")
    if not 0 <= args.phase_jitter <= 180:
        raise ValueError("--phase-jitter must be in [0, 180] degrees")
    if args.phase_jitter and args.head != "equivariant":
        raise ValueError("--phase-jitter turns the equivariant head's roll phase: it needs --head equivariant")
    if not 0 <= args.colour_jitter <= 1:
        raise ValueError("--colour-jitter must be in [0, 1]")
    if not 0 <= args.light_jitter <= 1:
        raise ValueError("--light-jitter must be in [0, 1]")
    if args.plateau_patience < 0:
        raise ValueError("--plateau-patience must be >= 0")
    if args.backbone == "resnet18" and args.group_order != 1:
        raise ValueError("--backbone resnet18 has no rotation group; drop --group-order (or give 1)")
    if args.pretrained is not None:
        if args.backbone != "resnet18" or args.width != 1.0:
            raise ValueError("--pretrained loads ImageNet ResNet18 weights: it needs --backbone resnet18 at --width 1")
        if args.resume is None and not Path(args.pretrained).is_file():  # a resume has the weights already
            raise ValueError(f"--pretrained {args.pretrained}: no such file")


def warn_if_not_exact(args: TrainConfig) -> None:
    """One warning line when an equivariant model gets a crop that breaks its exact equivariance."""
    if args.group_order > 1 and not is_exact_size(args.crop_size):
        below, above = nearest_exact_sizes(args.crop_size)
        LOG.warning("--crop-size %d is not 1 mod 32: the N=%d model will not be exactly equivariant to "
                    "90-degree rotations; nearest exact sizes are %d and %d", args.crop_size, args.group_order,
                    below, above)


def parse_run_args(argv: Optional[List[str]]) -> TrainConfig:
    """The run's config; with --resume, the run's stored config with the run-time options given now
    (TrainConfig.resumed refuses any other)."""
    parser = build_parser()
    args = parser.parse_args(argv)
    given = explicit_options(parser, argv if argv is not None else sys.argv[1:])
    if args.resume is None:
        if args.out is None:
            parser.error("--out RUN_DIR is required (or --resume RUN_DIR)")
        if args.backbone == "resnet18" and "group_order" not in given:
            args.group_order = 1
        if args.head is None:
            args.head = default_head(args.group_order)
        if args.phase_jitter is None:
            args.phase_jitter = default_phase_jitter(args.head, args.group_order)
        if args.kernels is None:
            args.kernels = default_kernels(args.group_order, args.backbone)
        return TrainConfig.from_namespace(args)
    changes = {key: getattr(args, key) for key in given | ({"data"} if args.data is not None else set())}
    stored = run_options(load_checkpoint(Path(args.resume) / LAST_NAME))
    return stored.resumed({**changes, "out": Path(args.resume), "resume": Path(args.resume)})


def run_options(payload: Dict[str, Any]) -> TrainConfig:
    """The config a checkpoint's run was made with (for resuming it, or for reopening its training and
    validation data)."""
    # options added after the run was made take their defaults (runtime/migration.py gives those that changed
    # what it did the values it ran with)
    return TrainConfig.from_options({**vars(build_parser().parse_args([])), **payload["args"]})


def explicit_options(parser: argparse.ArgumentParser, argv: List[str]) -> set:
    """Destinations of the options spelled out in ``argv`` (``--lr 1e-3`` and ``--lr=1e-3`` alike)."""
    given = set()
    for token in argv:
        action = parser._option_string_actions.get(token.split("=", 1)[0]) if token.startswith("-") else None
        if action is not None and action.dest != "help":
            given.add(action.dest)
    return given


def warn_if_too_few_to_calibrate(args: TrainConfig, splits: Splits) -> None:
    """For a run with uncertainty, one warning when sigma is calibrated on the frames that choose (the data
    too small for a calibration split of its own) and one when its conformal calibration is loose."""
    if not args.uncertainty:
        return
    if splits.calibration is None and args.calibration_frames is None:
        LOG.warning("no calibration split (too few frames): sigma is calibrated on the %d validation frames that "
                    "also choose best.ckpt and the fusion, so new frames fall outside it more often than stated; "
                    "give --calibration-frames N or more data", len(splits.val))
    warning = calibration_warning(len(splits.calibrating)) if args.calibration == "conformal" else None
    if warning:
        LOG.warning("%s; hold out more (--calibration-frames, --val-data)", warning)


def main(argv: Optional[List[str]] = None) -> int:
    args = parse_run_args(argv)
    validate_args(args)
    warn_if_not_exact(args)
    dist_ctx = DistContext.from_environment()
    if not dist_ctx.is_main:
        logging.getLogger().setLevel(logging.WARNING)
    if args.num_threads:
        torch.set_num_threads(args.num_threads)
    run_dir = Path(args.out)
    if args.resume is None and (run_dir / LAST_NAME).exists():
        raise ValueError(f"{run_dir} already holds a run; use --resume {run_dir} or another --out")
    run_dir.mkdir(parents=True, exist_ok=True)
    dist_ctx.initialise(resolve_device(args.device), args.dist_timeout)
    try:
        splits = load_splits(args)
        warn_if_too_few_to_calibrate(args, splits)
        LOG.info("training on %s (%d frames), validating on %d frames, calibrating on %d, %s backbone, N=%d, %s "
                 "head, width %g, %s, %d process(es)", splits.train.summary().get("format"), len(splits.train),
                 len(splits.val), len(splits.calibrating),
                 args.backbone, args.group_order, args.head, args.width, args.device, dist_ctx.world_size)
        trainer = Trainer(args, run_dir, splits, dist_ctx)
        if args.resume is not None:
            payload = load_checkpoint(run_dir / LAST_NAME)
            restore_from(trainer, payload)
            LOG.info("resuming %s after epoch %d", run_dir, trainer.epoch)
            for note in payload["migrated"]:
                LOG.warning("%s", note)
        trainer.wrap_for_processes()
        final = trainer.run()
    finally:
        dist_ctx.close()
    if final:
        LOG.info("done: %d epochs, best validation score %.3f; checkpoints in %s",
                 trainer.epoch, trainer.log.best, run_dir)
    return 0


def cli(argv: Optional[List[str]] = None) -> int:
    return run_cli("eposenet-train", main, argv)


if __name__ == "__main__":
    raise SystemExit(cli())
