"""How a run chooses best.ckpt and judges a plateau: one validation score that weighs both errors.

Choosing on the position error alone kept checkpoints from before the model
had learned any orientation (issue 19). Each median is divided by the error of
always answering the mean training pose on the same validation frames, so the
two units (metres, degrees) weigh alike and the score reads as "how much
better than guessing": 2.0 is a model that learned nothing, 0 a perfect one.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass
from typing import Dict, Optional

from ..data.datasets.base import PoseDataset
from ..evaluation.metrics import mean_pose_errors

SCORE_KEY = "val_score"
CRITERION = ("val_score = validation median position error / mean-pose baseline's + validation median "
             "orientation error / mean-pose baseline's (lower is better; 2 is no better than the mean pose)")
# a median above this share of the mean-pose baseline's is a model that has not learned that quantity
UNTRAINED_SHARE = 0.75


@dataclass(frozen=True)
class Reference:
    """Median errors of the mean training pose on the validation frames: what the score divides by."""

    position_m: float
    orientation_deg: float

    @classmethod
    def between(cls, train: PoseDataset, val: PoseDataset) -> "Reference":
        errors = mean_pose_errors(train.positions, train.quaternions, val.positions, val.quaternions).summary()
        # a validation set at one pose would make the reference zero: floor it so the score stays finite
        return cls(max(errors["median_position_m"], 1e-6), max(errors["median_orientation_deg"], 1e-6))

    def to_dict(self) -> Dict[str, float]:
        return asdict(self)


def selection_score(median_position_m: float, median_orientation_deg: float, reference: Reference) -> float:
    """The score best.ckpt and the plateau stop are judged on (see the module docstring)."""
    return median_position_m / reference.position_m + median_orientation_deg / reference.orientation_deg


def untrained_warning(median_position_m: float, median_orientation_deg: float,
                      reference: Reference) -> Optional[str]:
    """One line saying what the model has not learned, or None when it beats the mean pose clearly on both."""
    missing = []
    if median_position_m > UNTRAINED_SHARE * reference.position_m:
        missing.append(f"position ({median_position_m:.3f} m against {reference.position_m:.3f} m)")
    if median_orientation_deg > UNTRAINED_SHARE * reference.orientation_deg:
        missing.append(f"orientation ({median_orientation_deg:.1f} deg against {reference.orientation_deg:.1f} deg)")
    if not missing:
        return None
    return ("the model has not learned " + " or ".join(missing) + " for always answering the mean training "
            "pose on the validation frames; train longer (--epochs) or check --lr")
