"""Which covariance fit belongs to each answer a model file publishes with a sigma: the regression's (the
checkpoint's calibration), the refined pose's (the retrieval's sigma widening) and the geometric pose's (the
map's calibration). The node scales each answer's sigma by its own fit; eposenet-model-info prints them."""
from __future__ import annotations

from typing import Any, Dict, Optional

from .geometric_pose import GEOMETRIC, GeometricRefiner
from .named_outputs import REFINED, REGRESSION
from .uncertainty import CovarianceFit, calibration_covariance


def answer_fits(model: Any, refine: bool = True, refiner: Optional[GeometricRefiner] = None
                ) -> Dict[str, Optional[CovarianceFit]]:
    """The covariance fit of each answer ``model`` may publish with a sigma, None where its file carries no
    fit: the regression or, with ``refine`` and retrieval data, the refined pose (models with uncertainty),
    and with a ``refiner`` the geometric pose (also without uncertainty, when its map is calibrated)."""
    calibrated_map = refiner is not None and refiner.factors is not None
    if not model.metadata.get("uncertainty"):  # only a calibrated map's geometric pose has a sigma then
        return {GEOMETRIC: refiner.covariance} if calibrated_map else {}
    regression = calibration_covariance(model.metadata)
    retrieval = getattr(model, "retrieval", None)
    if refine and retrieval is not None:
        fits = {REFINED: regression if retrieval.widening is None else retrieval.widening.covariance}
    else:
        fits = {REGRESSION: regression}
    if refiner is not None:  # an uncalibrated map's geometric pose goes out with its prior's sigma
        fits[GEOMETRIC] = refiner.covariance if calibrated_map else next(iter(fits.values()))
    return fits
