"""Retrieval-refined pose: look the frame up among the training frames and fuse the neighbours' poses
with the regressed one. numpy (and OpenCV) only: the node runs it beside onnxruntime.

The database compares one of two kinds of key (``keys``):

- ``appearance`` (the default): the roll-canonical thumbnail of the network's
  input crop (:mod:`eposenet_core.runtime.appearance`), which the roll phase
  makes roll-invariant, searched over a few phase offsets at the query;
- ``learned``: the network's own descriptor
  (:class:`eposenet_core.models.epose_net.DescribedEPoseNet`), for the
  equivariant head its roll-invariant vector.

Since the equivariant head answers ``R0(invariant) @ Rz(-theta)``, a
neighbour that looks like the query once both are rolled to their phases has
the query's orientation once rolled by ``theta_n - theta_q`` (minus the
winning offset), exactly for the group's rotations. Heads without a phase give
0 (no roll correction). See docs/retrieval.md for the fusion rule and the
benchmark behind its defaults.
"""
from __future__ import annotations

import base64
import io
import math
from dataclasses import asdict, dataclass, replace
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from .. import geometry
from . import nearest
from .appearance import QUERY_OFFSETS_DEG, canonical_thumbnails, side_of
from .disagreement import SigmaWidening, disagreement
from .vocabulary import Prediction
from .uncertainty import PLANAR

RETRIEVAL_KEY = "eposenet_retrieval"  # ONNX metadata entry (and TorchScript extra file) holding the database
PROJECTED_DIMS = 128  # whitened PCA dimensions kept: 100k frames then take 25 MB as float16
NEIGHBOUR_CHOICES = (1, 2, 4, 8, 16)
# softmax temperatures of the neighbours' weights (cosine similarity units); 0: their plain mean
TEMPERATURE_CHOICES = (0.0, 0.005, 0.01, 0.02, 0.05)
WEIGHT_GRID = np.round(np.linspace(0.0, 1.0, 11), 2)
# how fit_fusion sets the lookup's weights from the held-out frames' errors: the least-squares weight of the two
# error vectors with their correlation (the default), or as for two independent estimates (a ratio of medians,
# the default until 2026-12-23; docs/retrieval.md, "The fusion rule")
INDEPENDENT, CORRELATED = "independent", "correlated"
FUSION_WEIGHTS = (CORRELATED, INDEPENDENT)
DEFAULT_FUSION_WEIGHTS = CORRELATED
# the correlated weights leave out the frames whose regression or lookup error lies above this quantile of its
# own: a wrong match metres away would otherwise set the weight of every frame
TRIM_QUANTILE = 0.9
APPEARANCE, LEARNED = "appearance", "learned"
KEY_KINDS = (APPEARANCE, LEARNED)
_STORED_ARRAYS = ("mean", "projection", "descriptors", "positions", "quaternions", "phases")
# 1: learned keys only (no format entry); 2: key kinds, query offsets, sigma widening, 12 px appearance keys;
# 3: the fusion's temperature, appearance keys of any thumbnail side; 4: a rule for rolled queries;
# 5: appearance keys of the frame's centred square rather than of the network's crop; 6: the sigma widening
# carries its covariance fit (runtime/uncertainty.py, CovarianceFit); 7: the rolled rule a similarity floor;
# 8: the covariance fit states (x, y, yaw) thresholds; 9: the widening's factors per sigma bin; 10: the plain
# rule's lookup gate
DATABASE_FORMAT = 10
BINNED_FORMAT = 9  # one without a lookup gate, for nodes before format 10
PLANAR_FORMAT = 8  # one without sigma bins, for nodes before format 9
FLOOR_FORMAT = 7  # one whose covariance fit states no planar thresholds, for nodes before format 8
ONE_RULE_FORMAT = 3  # a database without a rule for rolled queries is written so, for nodes before format 4
ROLLED_RULE_FORMAT = 4  # a crop-keyed database with one, for nodes before format 5
SQUARE_FORMAT = 5  # a square-keyed database without a covariance fit, for nodes before format 6
COVARIANCE_FORMAT = 6  # one with a covariance fit and no similarity floor, for nodes before format 7
# where appearance keys are taken from: the network's input crop (formats 2-4) or the resized frame's largest
# centred square (format 5), which sees more of the frame (bench/RESULTS.md, "Retrieval key view")
CROP_VIEW, SQUARE_VIEW = "crop", "square"
KEY_VIEWS = (SQUARE_VIEW, CROP_VIEW)
# a query whose roll phase (with its winning offset) differs from its nearest frame's by more than this takes
# the rolled rule: past the +/-30 deg offsets it is keyed at, it is rolled away from the training frames
ROLLED_DEG = 30.0
# a query on the plain rule whose retrieved orientation differs from its regressed one by more than this [deg]
# takes the answer its rule trusts more alone: one of the two is then a gross error, under other light or people
# in view mostly the lookup's (docs/retrieval.md, "The lookup gate"); 180: no gate, as files before format 10
LOOKUP_GATE_DEG = 45.0
NO_GATE_DEG = 180.0


@dataclass(frozen=True)
class Fusion:
    """The fusion rule's parameters, fitted on the validation frames (:func:`fit_fusion`).

    The retrieved pose is the weighted mean of the ``neighbours`` most similar training frames
    (orientations rolled to the query's phase), weighted by a softmax of their similarities at
    ``temperature`` (0: equal weights); the answer moves from the regressed pose towards it by
    ``position_weight`` (linearly) and ``orientation_weight`` (along the shortest arc): 0 is the regression,
    1 the lookup.
    """

    neighbours: int = 1
    position_weight: float = 1.0
    orientation_weight: float = 1.0
    temperature: float = 0.0

    def to_dict(self) -> Dict[str, float]:
        return asdict(self)


def trusted_alone(fusion: Fusion) -> Fusion:
    """The rule of a query past the lookup gate: the neighbours of ``fusion`` alone where it weighs their
    orientation above one half, else the regression alone."""
    weight = 1.0 if fusion.orientation_weight > 0.5 else 0.0
    return replace(fusion, position_weight=weight, orientation_weight=weight)


def roll_quaternions(q: np.ndarray, angle: np.ndarray) -> np.ndarray:
    """(w, x, y, z) quaternions of ``R(q) @ Rz(angle)``: cameras rolled by ``angle`` [rad] about their axis."""
    half = 0.5 * np.asarray(angle, dtype=np.float64)
    roll = np.stack([np.cos(half), np.zeros_like(half), np.zeros_like(half), np.sin(half)], axis=-1)
    return geometry.quaternion_multiply(q, roll)


def mean_quaternion(q: np.ndarray, weights: Optional[np.ndarray] = None) -> np.ndarray:
    """Chordal mean [..., 4] of quaternions [..., K, 4], weighted by ``weights`` [..., K] (default equal):
    sign-aligned to the first, summed, normalised."""
    signs = np.sign(np.sum(q * q[..., :1, :], axis=-1, keepdims=True))
    weights = np.ones(q.shape[:-1]) if weights is None else np.asarray(weights, np.float64)
    total = np.sum(q * np.where(signs == 0, 1.0, signs) * weights[..., None], axis=-2)
    return geometry.canonical_quaternion(total / np.linalg.norm(total, axis=-1, keepdims=True))


@dataclass
class RetrievalDatabase:
    """Training frames as projected unit-norm keys with their poses and roll phases."""

    mean: np.ndarray          # [D] key mean of the training frames (0 for appearance keys)
    projection: np.ndarray    # [D, P] PCA (whitening for learned keys)
    descriptors: np.ndarray   # [M, P] float16, unit norm
    positions: np.ndarray     # [M, 3]
    quaternions: np.ndarray   # [M, 4]
    phases: np.ndarray        # [M] roll phase [rad]
    fusion: Fusion = Fusion()
    keys: str = LEARNED       # what the descriptors are: KEY_KINDS
    query_offsets_deg: Tuple[float, ...] = (0.0,)  # phase offsets a query is keyed at; the best match wins
    widening: Optional[SigmaWidening] = None  # the refined pose's sigma (models with uncertainty)
    rolled_fusion: Optional[Fusion] = None  # the rule of queries rolled past ROLLED_DEG (None: ``fusion``)
    key_view: str = CROP_VIEW  # appearance keys' source: CROP_VIEW or SQUARE_VIEW
    # a query takes the rolled rule only if its nearest frame is at least this similar (-inf: any); below it a
    # phase difference is more often another place than a rolled camera (docs/retrieval.md, "The fusion rule")
    rolled_min_similarity: float = -math.inf
    # a plain-rule query whose lookup's orientation is further than this from its regression's [deg] takes the
    # answer its rule trusts more alone, trusted_alone (NO_GATE_DEG: none, as in files before format 10)
    lookup_gate_deg: float = NO_GATE_DEG

    def __post_init__(self) -> None:
        # the exact similarity runs on a float32 copy: converting the float16 store on every frame would
        # cost more than the product itself
        self.reindex()

    def reindex(self, exact_limit: Optional[int] = None) -> None:
        """Choose the search (runtime/nearest.py): exact up to ``exact_limit`` frames (default
        :data:`nearest.EXACT_LIMIT`), over a float32 copy of the keys, or an HNSW graph past it, whose
        candidates are rescored from the float16 keys (the graph holds its own float32 copy)."""
        matrix = np.asarray(self.descriptors, np.float32)
        self._search = nearest.search_for(matrix, exact_limit)
        self._matrix = None if self._search.approximate else matrix

    @property
    def search(self) -> "nearest.ExactSearch | nearest.HnswSearch":
        """The search that proposes the frames a query is compared with."""
        return self._search

    @property
    def approximate(self) -> bool:
        """Whether neighbours come from an approximate (HNSW) search, rescored exactly."""
        return self._search.approximate

    def describe(self) -> str:
        """One phrase for logs: how many frames, which keys, which search."""
        search = (f"HNSW search, graph built in {self.search.build_seconds:.1f} s" if self.approximate
                  else "exact search")
        rolled = "" if self.rolled_fusion is None else f", a rule of its own past {ROLLED_DEG:g} deg of roll"
        gate = ("" if self.lookup_gate_deg >= NO_GATE_DEG else
                f", one answer alone past {self.lookup_gate_deg:g} deg of disagreement")
        return f"retrieval over {len(self):,} training frames ({self.keys} keys, {search}{rolled}{gate})"

    @classmethod
    def build(cls, descriptors: np.ndarray, phases: np.ndarray, positions: np.ndarray, quaternions: np.ndarray,
              dims: int = PROJECTED_DIMS, keys: str = LEARNED, key_view: str = CROP_VIEW) -> "RetrievalDatabase":
        """A database of raw keys [M, D] cut to ``dims`` principal directions. Learned descriptors are
        centred and whitened, so that no dimension (the bright zero-frequency ones, say) dominates the
        similarity; appearance keys are neither centred nor whitened, so their cosine similarity is that of
        the thumbnails' parts inside the training keys' principal subspace."""
        if keys not in KEY_KINDS:
            raise ValueError(f"unknown retrieval keys {keys!r} (one of {', '.join(KEY_KINDS)})")
        raw = np.asarray(descriptors, dtype=np.float64)
        if raw.ndim != 2 or len(raw) == 0:
            raise ValueError("a retrieval database needs descriptors [frames, dims] of at least one frame")
        mean = raw.mean(axis=0) if keys == LEARNED else np.zeros(raw.shape[1])
        _, singular, vt = np.linalg.svd(raw - mean, full_matrices=False)
        keep = max(1, min(dims, int(np.sum(singular > 1e-6 * max(singular[0], 1e-12)))))
        spread = singular[:keep] / np.sqrt(max(len(raw) - 1, 1)) if keys == LEARNED else np.ones(keep)
        projection = (vt[:keep].T / np.maximum(spread, 1e-12)).astype(np.float32)
        offsets = tuple(float(o) for o in QUERY_OFFSETS_DEG) if keys == APPEARANCE else (0.0,)
        database = cls(mean.astype(np.float32), projection, np.zeros((0, keep), np.float16),
                       np.zeros((0, 3), np.float32), np.zeros((0, 4), np.float32), np.zeros(0, np.float32),
                       keys=keys, query_offsets_deg=offsets, key_view=key_view)
        database.add(raw, phases, positions, quaternions)
        return database

    def query_keys(self, descriptors: np.ndarray, phases: np.ndarray, batch: np.ndarray,
                   views: Optional[np.ndarray] = None) -> np.ndarray:
        """Raw keys [B, O, D] of query frames at each of the database's offsets, from the network's
        descriptors [B, D], roll phases [B], input crops [B, 3, S, S] and, for square-keyed appearance keys,
        the frames' key views [B, 3, V, V] (Preprocessing.for_inference_with_view)."""
        if self.keys == APPEARANCE:
            return canonical_thumbnails(self.key_source(batch, views), phases, self.query_offsets_deg,
                                        side_of(self.projection.shape[0]))
        return np.asarray(descriptors)[:, None, :]

    def key_source(self, batch: np.ndarray, views: Optional[np.ndarray]) -> np.ndarray:
        """What appearance keys are taken from: the crops, or the key views this database needs."""
        if self.key_view == CROP_VIEW:
            return batch
        if views is None:
            raise ValueError("this model's retrieval keys are taken from the frame's centred square: pass the key "
                             "views (Preprocessing.for_inference_with_view) with the batch")
        return views

    def add(self, descriptors: np.ndarray, phases: np.ndarray, positions: np.ndarray,
            quaternions: np.ndarray) -> None:
        """Append frames (raw network descriptors, phases and poses) under the existing whitening."""
        self.descriptors = np.concatenate([self.descriptors, self.project(descriptors).astype(np.float16)])
        self.positions = np.concatenate([self.positions, np.asarray(positions, np.float32)])
        self.quaternions = np.concatenate([self.quaternions, np.asarray(quaternions, np.float32)])
        self.phases = np.concatenate([self.phases, np.asarray(phases, np.float32)])
        self.reindex()

    def __len__(self) -> int:
        return len(self.descriptors)

    @property
    def memory_bytes(self) -> int:
        """What the database holds in memory (its float32 similarity matrix and search graph included)."""
        return self._search.memory_bytes + sum(a.nbytes for a in (
            self.mean, self.projection, self.descriptors, self.positions, self.quaternions, self.phases,
            *([] if self._matrix is None else [self._matrix])))

    def project(self, descriptors: np.ndarray) -> np.ndarray:
        """Projected unit-norm keys [..., P] of raw keys [..., D]."""
        raw = np.asarray(descriptors, np.float32)
        # one 2-D product: numpy's stacked matmul does not reach BLAS and costs several times more
        z = ((raw.reshape(-1, raw.shape[-1]) - self.mean) @ self.projection).reshape(*raw.shape[:-1], -1)
        return z / np.maximum(np.linalg.norm(z, axis=-1, keepdims=True), 1e-12)

    def neighbours(self, queries: np.ndarray, k: int) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(indices [B, k], cosine similarities [B, k], winning offsets [B, k] in deg) of the ``k`` training
        frames most similar to raw query keys [B, D] or [B, O, D] (O offsets, of which the best counts). Past
        the exact search's limit the frames compared are the HNSW graph's candidates (runtime/nearest.py)."""
        queries = np.asarray(queries)
        if queries.ndim == 2:
            queries = queries[:, None, :]
        k = max(1, min(int(k), len(self)))
        projected = self.project(queries)
        candidates = self._search.candidates(projected, k)  # [B, C] frame indices, -1 padding; None: all
        if candidates is None:  # the exact search, or a graph that found too few (its keys: float16 only)
            matrix = self._matrix if self._matrix is not None else self.descriptors.astype(np.float32)
            per_offset = (projected.reshape(-1, projected.shape[-1]) @ matrix.T).reshape(
                len(queries), queries.shape[1], -1)  # [B, O, M]
        else:
            compared = self.descriptors[np.maximum(candidates, 0)].astype(np.float32)  # [B, C, P]
            per_offset = np.where(candidates[:, None, :] >= 0,
                                  np.matmul(projected, compared.transpose(0, 2, 1)), -np.inf)  # [B, O, C]
        best_offset = np.argmax(per_offset, axis=1)
        similarity = np.take_along_axis(per_offset, best_offset[:, None, :], axis=1)[:, 0]
        top = np.argpartition(-similarity, k - 1, axis=1)[:, :k]
        order = np.argsort(-np.take_along_axis(similarity, top, axis=1), axis=1)
        top = np.take_along_axis(top, order, axis=1)  # positions among the frames compared
        if queries.shape[1] == len(self.query_offsets_deg):
            offsets = np.asarray(self.query_offsets_deg, np.float64)
        elif queries.shape[1] == 1:
            offsets = np.zeros(1)  # a query keyed at its phase alone
        else:
            raise ValueError(f"query keys at {queries.shape[1]} offsets; this database searches "
                             f"{len(self.query_offsets_deg)}")
        frames = top if candidates is None else np.take_along_axis(candidates, top, axis=1)
        return (frames, np.take_along_axis(similarity, top, axis=1),
                offsets[np.take_along_axis(best_offset, top, axis=1)])

    def lookup(self, queries: np.ndarray, phases: np.ndarray, k: int, temperature: float = 0.0
               ) -> Tuple[np.ndarray, np.ndarray]:
        """The retrieved pose: weighted mean position [B, 3] of the ``k`` nearest frames and weighted mean of
        their orientations, each rolled by its phase minus the query's (plus the winning offset) [B, 4]. The
        weights are a softmax of the similarities at ``temperature``; 0 weighs the ``k`` alike."""
        positions, quaternions, _ = self.lookup_with_similarity(queries, phases, k, temperature)
        return positions, quaternions

    def lookup_with_similarity(self, queries: np.ndarray, phases: np.ndarray, k: int, temperature: float = 0.0
                               ) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`lookup` and the nearest frame's similarity [B] (how like a training frame the query looks)."""
        return self._pose_of(self.neighbours(queries, k), phases, k, temperature)

    def _pose_of(self, found: Tuple[np.ndarray, np.ndarray, np.ndarray], phases: np.ndarray, k: int,
                 temperature: float) -> Tuple[np.ndarray, np.ndarray, np.ndarray]:
        """:meth:`lookup_with_similarity` from the first ``k`` of :meth:`neighbours`' answer ``found``."""
        top, similarity, offsets = (part[:, :k] for part in found)
        weights = (np.ones_like(similarity, dtype=np.float64) if temperature <= 0 else
                   np.exp((similarity.astype(np.float64) - similarity[:, :1]) / temperature))
        weights /= weights.sum(axis=1, keepdims=True)
        query_phase = np.asarray(phases, np.float64)[:, None] + np.radians(offsets)
        rolled = roll_quaternions(self.quaternions[top].astype(np.float64),
                                  self.phases[top].astype(np.float64) - query_phase)
        positions = np.einsum("bk,bkd->bd", weights, self.positions[top].astype(np.float64))
        return positions, mean_quaternion(rolled, weights), similarity[:, 0].astype(np.float64)

    def relative_roll_deg(self, queries: np.ndarray, phases: np.ndarray) -> np.ndarray:
        """How far [deg, 0-180] each query is rolled from its nearest frame: their phases' difference, with
        the winning offset (0 for heads without a phase, whose offsets stay within +/-30 deg)."""
        return _relative_roll_deg(self.phases, self.neighbours(queries, 1), phases)

    def rolled_queries(self, queries: np.ndarray, phases: np.ndarray) -> np.ndarray:
        """Which queries [B] the rolled rule is for (where there is one): rolled past :data:`ROLLED_DEG` from a
        nearest frame at least :attr:`rolled_min_similarity` similar."""
        return self._rolled(self.neighbours(queries, 1), phases)

    def _rolled(self, found: Tuple[np.ndarray, np.ndarray, np.ndarray], phases: np.ndarray) -> np.ndarray:
        return (_relative_roll_deg(self.phases, found, phases) > ROLLED_DEG) & (
            found[1][:, 0] >= self.rolled_min_similarity)

    def looked_up(self, queries: np.ndarray, phases: np.ndarray, fusion: Optional[Fusion] = None,
                  regression: Optional[Prediction] = None
                  ) -> Tuple[np.ndarray, np.ndarray, np.ndarray, Tuple[Fusion, ...], np.ndarray]:
        """Each query's retrieved pose and nearest similarity, as :meth:`lookup_with_similarity`, by the
        neighbours and temperature of its rule; with the rules and each query's index into them. Given
        ``fusion``, every query takes it; else a query :meth:`rolled_queries` names takes ``rolled_fusion``
        where there is one, the others ``fusion``, and, given its ``regression``, one of those whose lookup
        lies past :attr:`lookup_gate_deg` from it takes :func:`trusted_alone` of ``fusion``, the last rule. One
        search serves every rule."""
        rules = (fusion,) if fusion is not None else (
            (self.fusion,) if self.rolled_fusion is None else (self.fusion, self.rolled_fusion))
        found = self.neighbours(queries, max(rule.neighbours for rule in rules))
        which = np.zeros(len(found[0]), np.int64) if len(rules) == 1 else self._rolled(found, phases).astype(np.int64)
        answers = [self._pose_of(found, phases, rule.neighbours, rule.temperature) for rule in rules]
        positions, quaternions, similarity = (_per_query(which, parts) for parts in zip(*answers))
        if fusion is None and regression is not None and self.lookup_gate_deg < NO_GATE_DEG:
            gated = (which == 0) & past_gate(regression, quaternions, self.lookup_gate_deg)
            rules, which = (*rules, trusted_alone(self.fusion)), np.where(gated, len(rules), which)
        return positions, quaternions, similarity, rules, which

    def refine(self, regression: Prediction, queries: np.ndarray, phases: np.ndarray,
               fusion: Optional[Fusion] = None) -> Prediction:
        """The regressed poses fused with the retrieved ones by ``fusion`` (default: each query's fitted rule,
        :meth:`looked_up`); with a widening and a regression with sigma, the sigma widened by their
        disagreement and by the frame's dissimilarity to its nearest training frame (runtime/disagreement.py)."""
        positions, quaternions, similarity, rules, which = self.looked_up(queries, phases, fusion, regression)
        refined = fuse_each(regression, positions, quaternions, rules, which)
        if self.widening is None or regression.sigma is None:
            return refined
        sigma = self.widening.widened(regression.sigma, disagreement(regression, positions, quaternions),
                                      1.0 - similarity)
        return Prediction(refined.position, refined.quaternion, sigma)

    def to_text(self) -> str:
        """The database as base64 text (a compressed npz), for an ONNX metadata entry."""
        buffer = io.BytesIO()
        # a learned-key database without a widening or temperature is written as before appearance keys
        # existed, so a node of that version still reads it; the new entries come with a format number
        gated = self.lookup_gate_deg < NO_GATE_DEG
        legacy = (self.keys == LEARNED and self.widening is None and self.fusion.temperature == 0
                  and self.rolled_fusion is None and not gated)
        fusion = [self.fusion.neighbours, self.fusion.position_weight, self.fusion.orientation_weight]
        square = self.keys == APPEARANCE and self.key_view == SQUARE_VIEW
        floor = self.rolled_fusion is not None and math.isfinite(self.rolled_min_similarity)
        fitted = self.widening is not None and self.widening.covariance is not None
        planar = fitted and PLANAR in self.widening.covariance.thresholds
        binned = self.widening is not None and self.widening.bins is not None
        extra = {} if legacy else {
            "format": np.array(DATABASE_FORMAT if gated else BINNED_FORMAT if binned else PLANAR_FORMAT if planar
                               else FLOOR_FORMAT if floor
                               else COVARIANCE_FORMAT if fitted else SQUARE_FORMAT if square
                               else ONE_RULE_FORMAT if self.rolled_fusion is None else ROLLED_RULE_FORMAT),
            "keys": np.array(self.keys),
            **({"key_view": np.array(SQUARE_VIEW)} if square else {}),
            **({} if self.rolled_fusion is None else
               {"rolled_fusion": np.array(list(asdict(self.rolled_fusion).values()), np.float64)}),
            "query_offsets_deg": np.asarray(self.query_offsets_deg, np.float64),
            **({} if self.widening is None else {"widening": self.widening.to_array()}),
            **({"widening_bins": self.widening.bins_array()} if binned else {}),
            **({"rolled_min_similarity": np.array(self.rolled_min_similarity, np.float64)} if floor else {}),
            **({"lookup_gate_deg": np.array(self.lookup_gate_deg, np.float64)} if gated else {})}
        np.savez_compressed(buffer, mean=self.mean, projection=self.projection, descriptors=self.descriptors,
                            positions=self.positions, quaternions=self.quaternions, phases=self.phases, **extra,
                            fusion=np.array(fusion if legacy else [*fusion, self.fusion.temperature], np.float64))
        return base64.b64encode(buffer.getvalue()).decode("ascii")

    @classmethod
    def from_text(cls, text: str) -> "RetrievalDatabase":
        """Inverse of :meth:`to_text`; a damaged entry raises ValueError."""
        try:
            with np.load(io.BytesIO(base64.b64decode(text.encode("ascii"), validate=True))) as data:
                parts = {key: data[key] for key in data.files}
            version = int(parts.pop("format", 1))
            keys = str(parts.pop("keys", LEARNED))  # files from before appearance keys hold learned ones
        except Exception as exc:  # base64, zip and key errors alike: the entry is not a database
            raise ValueError(f"the retrieval data in the model file is damaged ({type(exc).__name__})") from exc
        if version > DATABASE_FORMAT or keys not in KEY_KINDS:
            raise ValueError(f"the retrieval data in the model file is of a newer eposenet (format {version}, keys "
                             f"{keys!r}); update eposenet, or export with --no-retrieval")
        try:
            fusion = Fusion(*[float(v) for v in parts.pop("fusion").tolist()])  # formats 1-2: no temperature
            offsets = tuple(float(o) for o in parts.pop("query_offsets_deg", (0.0,)))
            widening = SigmaWidening.from_array(parts.pop("widening")) if "widening" in parts else None
            if "widening_bins" in parts:  # formats 1-8: one factor per axis
                widening = widening.with_bins_array(parts.pop("widening_bins"))
            key_view = str(parts.pop("key_view", CROP_VIEW))  # formats 2-4: keys of the network's crop
            rolled = (Fusion(*[float(v) for v in parts.pop("rolled_fusion").tolist()]) if "rolled_fusion" in parts
                      else None)  # formats 1-3: one rule for every query
            floor = float(parts.pop("rolled_min_similarity", -math.inf))  # formats 1-6: any similarity
            gate = float(parts.pop("lookup_gate_deg", NO_GATE_DEG))  # formats 1-9: no gate
            arrays = {name: parts.pop(name) for name in _STORED_ARRAYS}
            if parts:
                raise KeyError(", ".join(sorted(parts)))
        except Exception as exc:
            raise ValueError(f"the retrieval data in the model file is damaged ({type(exc).__name__})") from exc
        if not (len(arrays["descriptors"]) == len(arrays["positions"]) == len(arrays["quaternions"])
                == len(arrays["phases"])) or arrays["projection"].shape[1] != arrays["descriptors"].shape[1]:
            raise ValueError("the retrieval data in the model file is inconsistent (frame counts or dimensions)")
        if key_view not in KEY_VIEWS:
            raise ValueError(f"the retrieval data in the model file is inconsistent (key view {key_view!r})")
        if keys == APPEARANCE:
            try:
                side_of(arrays["projection"].shape[0])
            except ValueError as exc:
                raise ValueError(f"the retrieval data in the model file is inconsistent ({exc})") from None
        if not (floor == -math.inf or -1.0 <= floor <= 1.0):
            raise ValueError(f"the retrieval data in the model file is inconsistent (rolled similarity floor {floor})")
        if not 0.0 < gate <= NO_GATE_DEG:
            raise ValueError(f"the retrieval data in the model file is inconsistent (lookup gate {gate} deg)")
        if not all(rule.temperature >= 0 and rule.neighbours >= 1 for rule in (fusion, rolled) if rule is not None):
            raise ValueError("the retrieval data in the model file is inconsistent (a fusion rule with a negative "
                             "temperature or no neighbours)")
        # checked first: building the search (a graph past nearest.EXACT_LIMIT frames) is the costly part
        return cls(**arrays, fusion=_whole(fusion), keys=keys, query_offsets_deg=offsets, widening=widening,
                   rolled_fusion=None if rolled is None else _whole(rolled), key_view=key_view,
                   rolled_min_similarity=floor, lookup_gate_deg=gate)


def _whole(fusion: Fusion) -> Fusion:
    """The rule as read from a file (float array) with its neighbour count an int again."""
    return replace(fusion, neighbours=int(fusion.neighbours))


def fuse(regression: Prediction, positions: np.ndarray, quaternions: np.ndarray, fusion: Fusion) -> Prediction:
    """Move the regressed pose towards the retrieved one by the fusion's weights; sigma is kept."""
    position = regression.position + fusion.position_weight * (positions - regression.position)
    quaternion = geometry.slerp(regression.quaternion, quaternions,
                                np.full(len(quaternions), fusion.orientation_weight))
    return Prediction(position, quaternion, regression.sigma)


def fuse_each(regression: Prediction, positions: np.ndarray, quaternions: np.ndarray, rules: Sequence[Fusion],
              which: np.ndarray) -> Prediction:
    """:func:`fuse` with each frame's rule, ``rules[which[i]]`` for frame i."""
    fused = [fuse(regression, positions, quaternions, rule) for rule in rules]
    return Prediction(_per_query(which, [f.position for f in fused]),
                      _per_query(which, [f.quaternion for f in fused]), regression.sigma)


def past_gate(regression: Prediction, quaternions: np.ndarray, gate_deg: float) -> np.ndarray:
    """Which queries [B] have a retrieved orientation further than ``gate_deg`` from the regressed one."""
    return geometry.orientation_error_deg(regression.quaternion, quaternions) > gate_deg


def _per_query(which: np.ndarray, options: Sequence[np.ndarray]) -> np.ndarray:
    """``options[which[i]][i]`` for each query i, of options [B, ...] alike."""
    return np.stack(options, axis=1)[np.arange(len(which)), which]


def _relative_roll_deg(frame_phases: np.ndarray, found: Tuple[np.ndarray, np.ndarray, np.ndarray],
                       phases: np.ndarray) -> np.ndarray:
    """|nearest frame's phase - (query's phase + winning offset)| [deg], wrapped to 0-180."""
    top, _, offsets = found
    query = np.asarray(phases, np.float64) + np.radians(offsets[:, 0])
    difference = frame_phases[top[:, 0]].astype(np.float64) - query
    return np.degrees(np.abs(np.angle(np.exp(1j * difference))))


def fit_fusion(database: RetrievalDatabase, regression: Prediction, queries: np.ndarray, phases: np.ndarray,
               positions_gt: np.ndarray, quaternions_gt: np.ndarray,
               neighbour_choices: Sequence[int] = NEIGHBOUR_CHOICES,
               temperature_choices: Sequence[float] = TEMPERATURE_CHOICES,
               weights: str = DEFAULT_FUSION_WEIGHTS) -> Tuple[Fusion, Dict[str, float]]:
    """The fusion rule that best answers held-out frames, and its validation medians.

    For each neighbour count and temperature the weights come from the frames' errors in one closed form,
    rounded to the weight grid: choosing them by the fused median over a grid followed the noise of a few
    dozen frames (bench/RESULTS.md, "Retrieval-refined pose"). ``weights`` INDEPENDENT takes the
    inverse-variance weight of two independent estimates, ``m_regression^2 / (m_regression^2 + m_lookup^2)``
    with m the median error of each; CORRELATED (the default) the least-squares weight of the error vectors a
    (regression) and b (lookup), ``sum a.(a - b) / sum |a - b|^2`` over the frames at or below TRIM_QUANTILE
    of both errors (orientation errors as rotation vectors), which is 0 where the lookup errs the same way and
    no less.
    The count and temperature are then chosen by the sum of the fused pose's two medians, each relative to
    the regression's, so neither unit dominates (ties go to fewer neighbours and the lower temperature). The
    weights stand even where no pair beats the regression on these frames: falling back to the regression
    alone there was a switch on a few dozen frames' noise, and cost test accuracy and seed spread
    (docs/retrieval.md, "The fusion rule").
    The lookup gate (RetrievalDatabase.lookup_gate_deg) acts on the answer alone: the fit sees every frame's
    fused pose, its gross errors trimmed as above (fitting on the frames inside the gate alone gave the lookup
    more weight than a new route wanted, docs/retrieval.md, "The lookup gate").
    """
    if weights not in FUSION_WEIGHTS:
        raise ValueError(f"fusion weights must be one of {', '.join(FUSION_WEIGHTS)}, got '{weights}'")
    base = _medians(regression.position, regression.quaternion, positions_gt, quaternions_gt)
    best: Tuple[float, Fusion, Dict[str, float]] = (float("inf"), Fusion(1, 0.0, 0.0), base)
    counts = sorted({min(k, len(database)) for k in neighbour_choices})
    for k, temperature in [(k, t) for k in counts for t in sorted(set(temperature_choices)) if k > 1 or t == 0]:
        looked_t, looked_q = database.lookup(queries, phases, k, temperature)
        if weights == CORRELATED:
            w_t, w_q = _correlated_weights(regression, looked_t, looked_q, positions_gt, quaternions_gt)
        else:
            looked = _medians(looked_t, looked_q, positions_gt, quaternions_gt)
            w_t, w_q = (_inverse_variance_weight(base[key], looked[key]) for key in ("position_m", "orientation_deg"))
        fusion = Fusion(k, w_t, w_q, float(temperature))
        fused = fuse(regression, looked_t, looked_q, fusion)
        medians = _medians(fused.position, fused.quaternion, positions_gt, quaternions_gt)
        score = (medians["position_m"] / max(base["position_m"], 1e-9)
                 + medians["orientation_deg"] / max(base["orientation_deg"], 1e-9))
        if score < best[0]:
            best = (score, fusion, medians)
    return best[1], {**{f"fused_{k}": v for k, v in best[2].items()},
                     **{f"regression_{k}": v for k, v in base.items()}}


def _inverse_variance_weight(regression_error: float, lookup_error: float) -> float:
    """The lookup's weight on the grid: regression_error^2 / (regression_error^2 + lookup_error^2)."""
    a, b = regression_error ** 2, lookup_error ** 2
    weight = a / (a + b) if a + b > 0 else 0.0
    return _on_grid(weight)


def _correlated_weights(regression: Prediction, positions: np.ndarray, quaternions: np.ndarray,
                        positions_gt: np.ndarray, quaternions_gt: np.ndarray) -> Tuple[float, float]:
    """The lookup's least-squares (position, orientation) weights on the grid (see :func:`fit_fusion`)."""
    def error_vectors(q: np.ndarray) -> np.ndarray:
        return geometry.rotation_vector(geometry.quaternion_multiply(geometry.quaternion_conjugate(quaternions_gt),
                                                                     q))

    pairs = ((regression.position - positions_gt, positions - positions_gt),
             (error_vectors(regression.quaternion), error_vectors(quaternions)))
    return tuple(_least_squares_weight(a, b) for a, b in pairs)


def _least_squares_weight(a: np.ndarray, b: np.ndarray) -> float:
    """The w in [0, 1] on the grid that minimises sum |a + w (b - a)|^2 over the frames whose |a| and |b| lie
    at or below TRIM_QUANTILE of their own (over every frame where none does: a handful of frames can trim
    each other away)."""
    if len(a) == 0:
        return 0.0
    norm_a, norm_b = np.linalg.norm(a, axis=1), np.linalg.norm(b, axis=1)
    kept = (norm_a <= np.quantile(norm_a, TRIM_QUANTILE)) & (norm_b <= np.quantile(norm_b, TRIM_QUANTILE))
    if kept.any():
        a, b = a[kept], b[kept]
    spread = float(np.sum((a - b) ** 2))
    weight = float(np.sum(a * (a - b))) / spread if spread > 0 else 0.0
    return _on_grid(min(max(weight, 0.0), 1.0))


def _on_grid(weight: float) -> float:
    return float(WEIGHT_GRID[np.argmin(np.abs(WEIGHT_GRID - weight))])


def _medians(positions, quaternions, positions_gt, quaternions_gt) -> Dict[str, float]:
    return {"position_m": float(np.median(geometry.position_error(positions, positions_gt))),
            "orientation_deg": float(np.median(geometry.orientation_error_deg(quaternions, quaternions_gt)))}
