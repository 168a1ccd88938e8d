"""The retrieval database of a run: its training frames keyed through its own network, the fusion rule
fitted on its held-out validation frames, then those frames added for lookup (see runtime/retrieval.py)."""
from __future__ import annotations

import logging
from typing import Dict, Tuple

import numpy as np

from ..data.datasets.base import PoseDataset
from .inference import describe_dataset
from ..runtime.named_outputs import NamedOutputModel
from ..runtime.disagreement import SigmaWidening, disagreement, fit_widening
from ..runtime.retrieval import APPEARANCE, RetrievalDatabase, fit_fusion, fuse
from ..runtime.vocabulary import Prediction

LOG = logging.getLogger("eposenet.retrieval")


def build_database(model: NamedOutputModel, train: PoseDataset, val: PoseDataset, keys: str = APPEARANCE,
                   batch_size: int = 32) -> Tuple[RetrievalDatabase, Dict[str, float]]:
    """(database of ``keys``, validation medians of the regression and of the fitted fusion).

    The fusion is fitted with the training frames alone in the database, so the validation frames are
    new to it, as a deployment frame is; they join the database afterwards, keyed as training frames are
    (appearance keys at their phase alone).
    """
    LOG.info("keying %d training and %d validation frames for retrieval (%s keys)", len(train), len(val), keys)
    appearance = keys == APPEARANCE
    _, descriptors, phases = describe_dataset(model, train, batch_size,
                                              appearance_offsets=(0.0,) if appearance else None)
    database = RetrievalDatabase.build(descriptors[:, 0] if appearance else descriptors, phases, train.positions,
                                       train.quaternions, keys=keys)
    val_regression, val_keys, val_phases = describe_dataset(
        model, val, batch_size, appearance_offsets=database.query_offsets_deg if appearance else None)
    database.fusion, report = fit_fusion(database, val_regression, val_keys, val_phases,
                                         val.positions, val.quaternions)
    if val_regression.sigma is not None:
        database.widening = fitted_widening(database, val_regression, val_keys, val_phases, val)
    at_phase = val_keys[:, database.query_offsets_deg.index(0.0)] if appearance else val_keys
    database.add(at_phase, val_phases, val.positions, val.quaternions)
    LOG.info("fusion fitted on validation: %d neighbour(s) at temperature %g, position weight %.1f, orientation "
             "weight %.1f (validation median %.3f m / %.2f deg, regression alone %.3f m / %.2f deg)",
             database.fusion.neighbours, database.fusion.temperature, database.fusion.position_weight,
             database.fusion.orientation_weight,
             report["fused_position_m"], report["fused_orientation_deg"], report["regression_position_m"],
             report["regression_orientation_deg"])
    return database, report


def fitted_widening(database: RetrievalDatabase, regression: Prediction, keys: np.ndarray, phases: np.ndarray,
                    val: PoseDataset) -> SigmaWidening:
    """The sigma widening of the refined pose, fitted on the validation frames (not yet in the database)."""
    positions, quaternions, similarity = database.looked_up(keys, phases)
    refined = fuse(regression, positions, quaternions, database.fusion)
    errors = disagreement(refined, val.positions, val.quaternions)  # the refined pose's distance to the truth
    widening = fit_widening(regression.sigma, disagreement(regression, positions, quaternions), errors,
                            1.0 - similarity)
    LOG.info("sigma of the refined pose fitted on validation: disagreement weights %.3g (position) and %.3g "
             "(orientation), dissimilarity weights %.3g and %.3g, factors %.3g and %.3g", widening.position_weight,
             widening.orientation_weight, widening.position_dissimilarity_weight,
             widening.orientation_dissimilarity_weight, widening.position_factor, widening.orientation_factor)
    return widening
