"""What a checkpoint holds of a training run, and a Trainer restored from it: the checkpoint schema's one home.

Its version and the upgrade of older files are in :mod:`eposenet_core.runtime.migration`; a key added here
that old files lack needs a step there.
"""
from __future__ import annotations

from typing import Any, Dict

import torch

from ..runtime.model_files import load_model_state, model_state
from .run_log import RunLog
from .selection import CRITERION


def checkpoint_payload(trainer: Any) -> Dict[str, Any]:
    """Everything a resumed run needs of a :class:`~eposenet_core.training.trainer.Trainer`, and what eval and
    export read (model, preprocessing, calibration). The Trainer is not imported here: it imports this module."""
    return {
        "model_config": trainer.model_config.to_dict(),
        "model": model_state(trainer.evaluated),
        **({} if trainer.average is None else {"training_model": model_state(trainer.model),
                                               "ema_steps": trainer.average.steps}),
        "loss": {k: v.detach().cpu() for k, v in trainer.criterion.state_dict().items()},
        "optimizer": trainer.optimizer.state_dict(),
        "scheduler": trainer.scheduler.state_dict(),
        "epoch": trainer.epoch,
        "args": trainer.config.to_checkpoint(),
        "preprocessing": trainer.preprocessing.to_dict(),
        "data_summary": {"train": trainer.splits.train.summary(), "val": trainer.splits.val.summary(),
                         **({} if trainer.splits.calibration is None
                            else {"calibration": trainer.splits.calibration.summary()})},
        "position_mean": [float(v) for v in trainer.position_mean],
        "position_scale": [float(v) for v in trainer.position_scale],
        "log": trainer.log.rows,
        "best": trainer.log.best,
        "elapsed": trainer.elapsed,
        "rng": {"torch": torch.get_rng_state()},
        "uncertainty_calibration": trainer.calibration,
        "selection": {"criterion": CRITERION, "reference": trainer.reference.to_dict()},
    }


def restore_from(trainer: Any, payload: Dict[str, Any]) -> None:
    """Put a (migrated) checkpoint's state back into a freshly built Trainer of the same config."""
    load_model_state(trainer.model, payload.get("training_model", payload["model"]))
    if trainer.average is not None:
        load_model_state(trainer.average.module, payload["model"])
        trainer.average.restore_steps(payload["ema_steps"])
    trainer.criterion.load_state_dict(payload["loss"])
    trainer.optimizer.load_state_dict(payload["optimizer"])
    trainer.scheduler.load_state_dict(payload["scheduler"])
    trainer.epoch = int(payload["epoch"])
    trainer.log = RunLog(trainer.run_dir, payload["log"], payload["best"])
    trainer.elapsed = float(payload["elapsed"])
    trainer.elapsed_at_start = trainer.elapsed
    trainer.calibration = payload["uncertainty_calibration"]
    # the schedule may have changed with --epochs: the next epoch trains at its rate under it
    for group, base in zip(trainer.optimizer.param_groups, trainer.scheduler.base_lrs):
        group["lr"] = base * trainer.lr_factor(trainer.epoch)
    torch.set_rng_state(payload["rng"]["torch"])
