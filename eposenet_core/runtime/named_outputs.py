"""From an exported network's named outputs to the answer: the regressed pose, its calibrated sigma and,
where the model file carries retrieval data, the lookup and the retrieval-refined pose.

Both runners (onnxruntime in :mod:`eposenet_core.runtime.onnx_runner`, torch in
:mod:`eposenet_core.runtime.model_files`) derive from :class:`NamedOutputModel` and only
say how to run the network; numpy only.
"""
from __future__ import annotations

from typing import Any, Dict, Optional, Tuple

import numpy as np

from .vocabulary import DESCRIPTOR_OUTPUT, PHASE_OUTPUT, POSE_OUTPUTS, UNCERTAINTY_OUTPUT, Prediction
from .preprocessing import Preprocessing
from .retrieval import RetrievalDatabase
from .uncertainty import calibrated_sigma

REGRESSION, LOOKUP, REFINED = "regression", "lookup", "refined"


class NamedOutputModel:
    """A pose model whose ``run`` returns the network's outputs by name; ``predict`` gives the product's answer
    (the refined pose when the file carries retrieval data and ``refine`` is on, else the regression)."""

    preprocessing: Preprocessing
    metadata: Dict[str, Any]
    device: str
    retrieval: Optional[RetrievalDatabase] = None
    refine: bool = True

    def run(self, batch: np.ndarray) -> Dict[str, np.ndarray]:
        raise NotImplementedError

    def predict(self, batch: np.ndarray, views: Optional[np.ndarray] = None) -> Prediction:
        """The answer for network crops ``batch``; ``views``, the frames' key views, where the retrieval
        keys need them (Preprocessing.for_inference_with_view gives both)."""
        values = self.run(batch)
        regression = self.regression(values)
        if self.refine and self.can_refine(values):
            return self.retrieval.refine(regression, self.query_keys(values, batch, views), values[PHASE_OUTPUT])
        return regression

    def predict_variants(self, batch: np.ndarray, views: Optional[np.ndarray] = None) -> Dict[str, Prediction]:
        """The regressed pose and, with retrieval data, the lookup alone and the refined pose, by name."""
        return self.variants_and_frames(batch, views)[0]

    def variants_and_frames(self, batch: np.ndarray, views: Optional[np.ndarray] = None, frames: int = 0
                            ) -> Tuple[Dict[str, Prediction], Optional[np.ndarray]]:
        """:meth:`predict_variants` and, given ``frames`` and retrieval data, the indices [B, frames] of each
        frame's most similar database frames (where the geometric pose looks for keyframes)."""
        values = self.run(batch)
        regression = self.regression(values)
        variants = {REGRESSION: regression}
        if not self.can_refine(values):
            return variants, None
        keys, phase = self.query_keys(values, batch, views), values[PHASE_OUTPUT]
        positions, quaternions = self.retrieval.lookup(keys, phase, 1)
        variants[LOOKUP] = Prediction(positions, quaternions, regression.sigma)
        variants[REFINED] = self.retrieval.refine(regression, keys, phase)
        return variants, self.retrieval.neighbours(keys, frames)[0] if frames else None

    def refined_and_frames(self, batch: np.ndarray, views: Optional[np.ndarray], frames: int
                           ) -> Tuple[Prediction, np.ndarray]:
        """The refined pose and the indices [B, frames] of each frame's most similar database frames: what
        the geometric pose needs per frame, without the lookup alone that :meth:`variants_and_frames` adds."""
        values = self.run(batch)
        keys, phase = self.query_keys(values, batch, views), values[PHASE_OUTPUT]
        return (self.retrieval.refine(self.regression(values), keys, phase),
                self.retrieval.neighbours(keys, frames)[0])

    def query_keys(self, values: Dict[str, np.ndarray], batch: np.ndarray,
                   views: Optional[np.ndarray] = None) -> np.ndarray:
        """The retrieval keys [B, O, D] of a batch the network answered with ``values``."""
        assert self.retrieval is not None
        return self.retrieval.query_keys(values[DESCRIPTOR_OUTPUT], values[PHASE_OUTPUT], batch, views)

    def can_refine(self, values: Dict[str, np.ndarray]) -> bool:
        return self.retrieval is not None and DESCRIPTOR_OUTPUT in values and PHASE_OUTPUT in values

    def regression(self, values: Dict[str, np.ndarray]) -> Prediction:
        sigma = calibrated_sigma(values.get(UNCERTAINTY_OUTPUT), self.metadata.get("uncertainty_calibration"))
        return Prediction(values[POSE_OUTPUTS[0]], values[POSE_OUTPUTS[1]], sigma)
