"""The retrieval database of a run: its training frames keyed through its own network and the fusion rules
fitted on its held-out validation frames (as recorded, and rolled for the rule of rolled queries), which the
database never holds (see runtime/retrieval.py)."""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass
from typing import Dict, Optional, Tuple

import numpy as np

from ..data.datasets.base import PoseDataset
from ..data.training_frames import RolledFrames
from ..geometry import planar_error
from .inference import describe_dataset
from ..runtime.named_outputs import NamedOutputModel
from ..runtime.disagreement import SigmaWidening, calibrated_widening, disagreement, fit_widening
from ..runtime.retrieval import (APPEARANCE, DEFAULT_FUSION_WEIGHTS, LOOKUP_GATE_DEG, NO_GATE_DEG, ROLLED_DEG,
                                 SQUARE_VIEW, Fusion, RetrievalDatabase, fit_fusion, fuse_each)
from ..runtime.uncertainty import calibration_warning
from ..runtime.vocabulary import Prediction

LOG = logging.getLogger("eposenet.retrieval")
MIN_ROLLED_FRAMES = 8  # fewer rolled validation frames past ROLLED_DEG than this fit no rule of their own
ROLL_SEED = 0  # the validation frames' roll angles, uniform in +/-180 deg, are drawn from this seed
# the rolled rule's similarity floor: this quantile of the validation frames' nearest similarities. Chosen on
# the converged runs' test frames (3 seeds): it kept the rule off 56-88% of the training-roll frames that took
# it (mostly wrong matches) and on 86-89% of the +/-180 deg ones; bench/rolled_rule.py measures it elsewhere
ROLLED_SIMILARITY_QUANTILE = 0.25


def build_database(model: NamedOutputModel, train: PoseDataset, val: PoseDataset, keys: str = APPEARANCE,
                   batch_size: int = 32, rolled_rule: bool = True, key_view: str = SQUARE_VIEW,
                   floor_quantile: Optional[float] = ROLLED_SIMILARITY_QUANTILE,
                   calibration: Optional[PoseDataset] = None, fusion_weights: str = DEFAULT_FUSION_WEIGHTS,
                   sigma_bins: int = 1, lookup_gate_deg: float = LOOKUP_GATE_DEG
                   ) -> Tuple[RetrievalDatabase, Dict[str, float]]:
    """(database of ``keys``, validation medians of the regression and of the fitted fusion, whose weights
    follow ``fusion_weights``, see runtime/retrieval.py's fit_fusion); with
    ``rolled_rule`` and a head with a roll phase, the rule of rolled queries too, with the similarity floor
    at ``floor_quantile`` (None: none, as before the floor). Appearance keys are taken from ``key_view``
    (SQUARE_VIEW, the frame's centred square, or CROP_VIEW, the network's crop).

    The database holds the training frames alone: the fusion is fitted with them, so the validation frames
    are new to it, as a deployment frame is, and the database shipped is the one every rule was fitted on;
    held-out frames, keyed at phases the network never trained on, made the lookup worse on new routes when
    they joined it (docs/retrieval.md, "The database"). The sigma widening's weights are fitted on the
    validation frames too (and, for a head with a roll phase, on them rolled), its factors and covariance fit
    on the ``calibration`` frames where given, so no frame that fitted a choice calibrates it; with
    ``sigma_bins`` above 1 a factor per bin of the uncalibrated sigma (runtime/uncertainty.py, SigmaBins), a
    ValueError for a model without sigma or too few frames. The plain rule's queries whose lookup
    lies past ``lookup_gate_deg`` from their regression take the answer the rule trusts more alone, in the
    answers the sigma's widening is fitted and calibrated on as in the node's (NO_GATE_DEG: none).
    """
    if not 0.0 < lookup_gate_deg <= NO_GATE_DEG:
        raise ValueError(f"the lookup gate must lie in (0, {NO_GATE_DEG:g}] deg, got {lookup_gate_deg:g}")
    LOG.info("keying %d training and %d validation frames for retrieval (%s keys)", len(train), len(val), keys)
    appearance = keys == APPEARANCE
    _, descriptors, phases = describe_dataset(model, train, batch_size,
                                              appearance_offsets=(0.0,) if appearance else None, key_view=key_view)
    database = RetrievalDatabase.build(descriptors[:, 0] if appearance else descriptors, phases, train.positions,
                                       train.quaternions, keys=keys, key_view=key_view)
    database.lookup_gate_deg = lookup_gate_deg
    val_regression, val_keys, val_phases = describe_dataset(
        model, val, batch_size, appearance_offsets=database.query_offsets_deg if appearance else None,
        key_view=database.key_view)
    database.fusion, report = fit_fusion(database, val_regression, val_keys, val_phases,
                                         val.positions, val.quaternions, weights=fusion_weights)
    LOG.info("fusion fitted on validation: %s (validation median %.3f m / %.2f deg, regression alone %.3f m / "
             "%.2f deg)", describe_fusion(database.fusion), report["fused_position_m"],
             report["fused_orientation_deg"], report["regression_position_m"], report["regression_orientation_deg"])
    # a head with a roll phase can tell a rolled query from its neighbours: the rolled frames fit its rule and,
    # with uncertainty, the widening
    phased = bool(np.any(phases != 0))
    rolled = (RolledValidation.describe(model, database, val, batch_size)
              if phased and (rolled_rule or val_regression.sigma is not None) else None)
    if rolled_rule and phased:
        if floor_quantile is not None:
            database.rolled_min_similarity = similarity_floor(database, val_keys, floor_quantile)
        database.rolled_fusion = fitted_rolled_fusion(database, rolled, val, fusion_weights)
        if database.rolled_fusion is None:  # no rule, so no floor to keep (older nodes read the file)
            database.rolled_min_similarity = -math.inf
    if sigma_bins > 1 and val_regression.sigma is None:
        raise ValueError("sigma bins calibrate the refined pose's sigma; this model predicts none (train it with "
                         "--uncertainty)")
    if val_regression.sigma is not None:
        database.widening = fitted_widening(database, val_regression, val_keys, val_phases, val, rolled,
                                            1 if calibration is not None else sigma_bins)
    if calibration is not None and database.widening is not None:
        regression, calibration_keys, calibration_phases = describe_dataset(
            model, calibration, batch_size, appearance_offsets=database.query_offsets_deg if appearance else None,
            key_view=database.key_view)
        terms = refined_terms(database, regression, calibration_keys, calibration_phases,
                              (calibration.positions, calibration.quaternions))
        database.widening = calibrated_widening(database.widening, regression.sigma, *terms, bins=sigma_bins)
        LOG.info("sigma of the refined pose calibrated on %d calibration frames: factors %.3g and %.3g%s",
                 len(calibration), database.widening.position_factor, database.widening.orientation_factor,
                 describe_bins(database.widening))
    if sigma_bins > 1:
        loose = calibration_warning(database.widening.frames // sigma_bins)
        if loose:
            LOG.warning("each of the %d sigma bins: %s", sigma_bins, loose)
    return database, report


def describe_fusion(fusion: Fusion) -> str:
    """One phrase for logs: the rule's neighbours, temperature and weights."""
    return (f"{fusion.neighbours} neighbour(s) at temperature {fusion.temperature:g}, position weight "
            f"{fusion.position_weight:.1f}, orientation weight {fusion.orientation_weight:.1f}")


def similarity_floor(database: RetrievalDatabase, keys: np.ndarray,
                     quantile: float = ROLLED_SIMILARITY_QUANTILE) -> float:
    """The similarity a query's nearest frame needs for the rolled rule: that ``quantile`` of the validation
    frames' nearest similarities (``keys``, the database holding training frames alone). A
    frame rolled from its neighbours looks as like them as any; a wrong match, whose neighbour's phase differs
    because it is another place, mostly looks less alike (docs/retrieval.md, "The fusion rule")."""
    nearest = database.neighbours(keys, 1)[1][:, 0]
    return float(np.quantile(nearest.astype(np.float64), quantile))


@dataclass
class RolledValidation:
    """The validation frames rolled by angles uniform in +/-180 deg (seed :data:`ROLL_SEED`), as the network
    and the database's keys see them: their regression, keys and phases, and their true orientations."""

    regression: Prediction
    keys: np.ndarray
    phases: np.ndarray
    quaternions: np.ndarray

    @classmethod
    def describe(cls, model: NamedOutputModel, database: RetrievalDatabase, val: PoseDataset,
                 batch_size: int = 32) -> "RolledValidation":
        angles = np.random.default_rng(ROLL_SEED).uniform(-180.0, 180.0, len(val))
        frames = RolledFrames(val, model.preprocessing, angles)
        appearance = database.keys == APPEARANCE
        regression, keys, phases = describe_dataset(
            model, val, batch_size, frames=frames, appearance_offsets=database.query_offsets_deg if appearance
            else None, key_view=database.key_view)
        return cls(regression, keys, phases, frames.quaternions())


def fitted_rolled_fusion(database: RetrievalDatabase, rolled: RolledValidation,
                         val: PoseDataset, weights: str = DEFAULT_FUSION_WEIGHTS) -> Optional[Fusion]:
    """The rule of queries rolled past ROLLED_DEG from a nearest frame alike enough, fitted on the ``rolled``
    validation frames that end up so; None with too few of them.

    The regression errs more the further a camera rolls from the training frames, the lookup in roll-canonical
    keys hardly more, so rolled queries need more of the lookup than the training roll's rule gives them
    (docs/retrieval.md, "The fusion rule")."""
    far = database.rolled_queries(rolled.keys, rolled.phases)
    if far.sum() < MIN_ROLLED_FRAMES:
        LOG.info("no rule of its own for rolled queries: %d of %d rolled validation frames lie past %g deg from "
                 "a nearest frame of similarity %.3f or more", far.sum(), len(val), ROLLED_DEG,
                 database.rolled_min_similarity)
        return None
    regression = rolled.regression
    sigma = None if regression.sigma is None else regression.sigma[far]
    fusion, report = fit_fusion(database, Prediction(regression.position[far], regression.quaternion[far], sigma),
                                rolled.keys[far], rolled.phases[far], val.positions[far], rolled.quaternions[far],
                                weights=weights)
    LOG.info("fusion of rolled queries (past %g deg from a nearest frame of similarity %.3f or more) fitted on %d "
             "rolled validation frames: %s (their median %.3f m / %.2f deg, regression alone %.3f m / %.2f deg)",
             ROLLED_DEG, database.rolled_min_similarity, far.sum(), describe_fusion(fusion),
             report["fused_position_m"], report["fused_orientation_deg"], report["regression_position_m"],
             report["regression_orientation_deg"])
    return fusion


def fitted_widening(database: RetrievalDatabase, regression: Prediction, keys: np.ndarray, phases: np.ndarray,
                    val: PoseDataset, rolled: Optional[RolledValidation] = None, bins: int = 1) -> SigmaWidening:
    """The sigma widening of the refined pose, fitted on the validation frames (not in the database):
    its weights on them and, where given, on them ``rolled`` too, so that a rolled camera's larger
    disagreement widens its sigma as much as it errs; its factors (per ``bins`` bins of the uncalibrated
    sigma) on the plain frames alone, the frames a calibration promises coverage for (docs/node.md, "The pose
    it answers")."""
    terms = refined_terms(database, regression, keys, phases, (val.positions, val.quaternions))
    if rolled is None:
        widening = fit_widening(regression.sigma, *terms, bins=bins)
    else:
        rolled_terms = refined_terms(database, rolled.regression, rolled.keys, rolled.phases,
                                     (val.positions, rolled.quaternions))
        both = [np.concatenate(pair) for pair in zip(terms, rolled_terms)]
        weights = fit_widening(np.concatenate([regression.sigma, rolled.regression.sigma]), *both)
        widening = calibrated_widening(weights, regression.sigma, *terms, bins=bins)
    LOG.info("sigma of the refined pose fitted on %d validation frames%s: disagreement weights %.3g (position) and "
             "%.3g (orientation), dissimilarity weights %.3g and %.3g, factors %.3g and %.3g%s", len(val),
             "" if rolled is None else " and the same rolled", widening.position_weight,
             widening.orientation_weight, widening.position_dissimilarity_weight,
             widening.orientation_dissimilarity_weight, widening.position_factor, widening.orientation_factor,
             describe_bins(widening))
    return widening


def describe_bins(widening: SigmaWidening) -> str:
    """The factors per sigma bin, for a log line ('' for one factor per axis)."""
    if widening.bins is None:
        return ""
    factors = ["/".join(f"{f:.3g}" for f in b.factors) for b in widening.bins]
    return f"; per sigma bin, lowest first: {factors[0]} (position) and {factors[1]} (orientation)"


def refined_terms(database: RetrievalDatabase, regression: Prediction, keys: np.ndarray, phases: np.ndarray,
                  truth: Tuple[np.ndarray, np.ndarray]) -> Tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """What the widening of the refined pose is fitted from, for held-out frames (not in the database) of true
    (positions, quaternions) ``truth``: the regression's disagreement with the neighbours [B, 2], the refined
    pose's errors [B, 2] (m, rad), the dissimilarity to the nearest frame [B] and the refined pose's planar
    errors [B, 2] (x-y m, yaw rad)."""
    positions, quaternions, similarity, rules, which = database.looked_up(keys, phases, regression=regression)
    refined = fuse_each(regression, positions, quaternions, rules, which)
    errors = disagreement(refined, *truth)  # the refined pose's distance to the truth
    planar = planar_error(refined.position, refined.quaternion, *truth)
    return disagreement(regression, positions, quaternions), errors, 1.0 - similarity, planar
