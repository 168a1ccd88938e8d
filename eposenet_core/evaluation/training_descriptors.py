"""The retrieval database of a run: its training frames described by its own network, the fusion rule
fitted on its held-out validation frames, then those frames added for lookup (see runtime/retrieval.py)."""
from __future__ import annotations

import logging
from typing import Dict, Tuple

from ..data.datasets.base import PoseDataset
from .inference import describe_dataset
from ..runtime.named_outputs import NamedOutputModel
from ..runtime.retrieval import RetrievalDatabase, fit_fusion

LOG = logging.getLogger("eposenet.retrieval")


def build_database(model: NamedOutputModel, train: PoseDataset, val: PoseDataset,
                   batch_size: int = 32) -> Tuple[RetrievalDatabase, Dict[str, float]]:
    """(database, validation medians of the regression and of the fitted fusion).

    The fusion is fitted with the training frames alone in the database, so the validation frames are
    new to it, as a deployment frame is; they join the database afterwards.
    """
    LOG.info("describing %d training and %d validation frames for retrieval", len(train), len(val))
    _, descriptors, phases = describe_dataset(model, train, batch_size)
    database = RetrievalDatabase.build(descriptors, phases, train.positions, train.quaternions)
    val_regression, val_descriptors, val_phases = describe_dataset(model, val, batch_size)
    database.fusion, report = fit_fusion(database, val_regression, val_descriptors, val_phases,
                                         val.positions, val.quaternions)
    database.add(val_descriptors, val_phases, val.positions, val.quaternions)
    LOG.info("fusion fitted on validation: %d neighbour(s), position weight %.1f, orientation weight %.1f "
             "(validation median %.3f m / %.2f deg, regression alone %.3f m / %.2f deg)",
             database.fusion.neighbours, database.fusion.position_weight, database.fusion.orientation_weight,
             report["fused_position_m"], report["fused_orientation_deg"], report["regression_position_m"],
             report["regression_orientation_deg"])
    return database, report
