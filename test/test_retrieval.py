"""Retrieval-refined pose: the descriptor is roll-invariant, the retrieved orientation rolls with the query,
the fusion is the rule written down, ONNX carries the database, and files without it keep working."""
import base64
import io
import numpy as np
import onnx
import pytest
import torch
from random_models import SIDE, random_model

from eposenet_core import geometry
from eposenet_core.models.epose_net import EPoseNet, ModelConfig
from eposenet_core.runtime.vocabulary import CheckpointError, METADATA_KEY, Prediction
from eposenet_core.runtime.model_files import (
    TorchPoseModel,
    export_onnx_graph,
    load_torch_model,
    model_from_checkpoint,
    model_state,
    save_onnx,
)
from eposenet_core.runtime.named_outputs import LOOKUP, REFINED, REGRESSION
from eposenet_core.runtime.onnx_runner import OnnxPoseModel
from eposenet_core.runtime.retrieval import (
    APPEARANCE,
    CORRELATED,
    INDEPENDENT,
    KEY_VIEWS,
    LOOKUP_GATE_DEG,
    NO_GATE_DEG,
    RETRIEVAL_KEY,
    Fusion,
    RetrievalDatabase,
    fit_fusion,
    fuse,
    mean_quaternion,
    roll_quaternions,
)
from eposenet_core.data.roll_augmentation import rolled_quaternion
from eposenet_core.runtime.appearance import QUERY_OFFSETS_DEG, canonical_thumbnails


def describe(model: EPoseNet, x: torch.Tensor):
    with torch.no_grad():
        _, quaternion, _, descriptor, phase = model.head.regress(model.feature_map(x).mean(dim=(2, 3)))
    return quaternion.double().numpy(), descriptor.double().numpy(), phase.double().numpy()


@pytest.mark.parametrize("group_order", [4, 8])
def test_descriptor_is_invariant_and_the_phase_turns_with_the_image(group_order):
    model = random_model(group_order)
    x = torch.rand(3, 3, SIDE, SIDE)
    _, descriptor, phase = describe(model, x)
    _, descriptor_rot, phase_rot = describe(model, torch.rot90(x, 1, dims=(2, 3)))
    assert np.abs(descriptor_rot - descriptor).max() < 1e-4 * np.abs(descriptor).max()
    # the head answers R0 @ Rz(-theta): a +90 deg camera roll is theta - 90 deg
    turn = np.angle(np.exp(1j * (phase_rot - phase + np.pi / 2)))
    assert np.abs(turn).max() < 1e-4
    # the check can fail: the paper's head's pooled features are not invariant
    _, mlp_descriptor, _ = describe(random_model(group_order, "mlp"), x)
    _, mlp_descriptor_rot, _ = describe(random_model(group_order, "mlp"), torch.rot90(x, 1, dims=(2, 3)))
    assert np.abs(mlp_descriptor_rot - mlp_descriptor).max() > 1e-2 * np.abs(mlp_descriptor).max()


@pytest.mark.parametrize("group_order", [4, 8])
def test_retrieved_orientation_rolls_with_the_query_exactly(group_order):
    """A query that is a training frame rolled by k quarter turns finds that frame, and the answer is the
    frame's ground-truth orientation rolled by k * 90 deg."""
    model = random_model(group_order)
    x = torch.rand(6, 3, SIDE, SIDE)
    _, descriptors, phases = describe(model, x)
    rng = np.random.default_rng(0)
    quats = geometry.canonical_quaternion(rng.normal(size=(6, 4)))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    database = RetrievalDatabase.build(descriptors, phases, rng.normal(size=(6, 3)), quats)
    for k in (1, 2, -1):
        _, query, query_phase = describe(model, torch.rot90(x, k, dims=(2, 3)))
        top, _, _ = database.neighbours(query, 1)
        assert top[:, 0].tolist() == list(range(6))
        _, looked = database.lookup(query, query_phase, 1)
        expected = np.stack([rolled_quaternion(q, 90.0 * k) for q in quats])
        assert geometry.orientation_error_deg(looked, expected).max() < 0.01
        # without the roll correction the answer is off by the roll itself
        assert geometry.orientation_error_deg(database.quaternions[top[:, 0]], expected).min() > 80


def smooth_images(count: int) -> torch.Tensor:
    """Random images with structure at the scale of a thumbnail cell (noise would average out)."""
    torch.manual_seed(count)
    return torch.nn.functional.interpolate(torch.rand(count, 3, 7, 7), size=(SIDE, SIDE), mode="bilinear")


@pytest.mark.parametrize("group_order", [4, 8])
def test_appearance_keys_are_roll_invariant_and_find_the_frame_whatever_the_roll(group_order):
    """Crops rotated back by their phase: a training frame rolled by quarter turns has its own key, is found,
    and its orientation comes back rolled by the turn; without the phase the key is another image's."""
    model = random_model(group_order)
    x = smooth_images(6)
    _, _, phases = describe(model, x)
    keys = canonical_thumbnails(x.numpy(), phases)[:, 0]
    rng = np.random.default_rng(3)
    quats = geometry.canonical_quaternion(rng.normal(size=(6, 4)))
    quats /= np.linalg.norm(quats, axis=1, keepdims=True)
    database = RetrievalDatabase.build(keys, phases, rng.normal(size=(6, 3)), quats, keys=APPEARANCE)
    assert database.query_offsets_deg == tuple(float(o) for o in QUERY_OFFSETS_DEG)
    for k in (1, 2, -1):
        rolled = torch.rot90(x, k, dims=(2, 3))
        _, _, rolled_phases = describe(model, rolled)
        assert np.abs(canonical_thumbnails(rolled.numpy(), rolled_phases)[:, 0] - keys).max() < 1e-3
        upright = canonical_thumbnails(rolled.numpy(), np.zeros(6))[:, 0]
        assert np.abs(upright - keys).max() > 0.1  # the check can fail: the phase is what undoes the roll
        queries = database.query_keys(None, rolled_phases, rolled.numpy())
        top, similarity, offsets = database.neighbours(queries, 1)
        assert top[:, 0].tolist() == list(range(6)) and np.all(offsets == 0) and similarity.min() > 0.99
        _, looked = database.lookup(queries, rolled_phases, 1)
        expected = np.stack([rolled_quaternion(q, 90.0 * k) for q in quats])
        assert geometry.orientation_error_deg(looked, expected).max() < 0.01


def test_the_winning_offset_rolls_the_neighbour():
    """A query whose phase is 20 deg off its true roll is matched at the -20 deg offset, and the answer is
    corrected by it."""
    x = smooth_images(5).numpy()
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (5, 1))
    database = RetrievalDatabase.build(canonical_thumbnails(x, np.zeros(5))[:, 0], np.zeros(5), np.zeros((5, 3)),
                                       quats, keys=APPEARANCE)
    queries = database.query_keys(None, np.radians([20.0]), x[:1])
    top, _, offsets = database.neighbours(queries, 1)
    assert top[0, 0] == 0 and offsets[0, 0] == -20.0
    _, looked = database.lookup(queries, np.radians([20.0]), 1)
    assert geometry.orientation_error_deg(looked, quats[:1])[0] < 1e-4  # 0 - (20 - 20): no roll left
    # the check can fail: at its phase alone the query is matched 20 deg off
    _, unsearched = database.lookup(queries[:, [QUERY_OFFSETS_DEG.index(0)]], np.radians([20.0]), 1)
    assert geometry.orientation_error_deg(unsearched, quats[:1])[0] > 19


def test_fused_pose_equals_the_hand_computed_fusion():
    # three training frames with 2-D descriptors; the query is nearest to frames 0 and 1
    raw = np.array([[1.0, 0.0], [0.8, 0.6], [-1.0, 0.1]])
    positions = np.array([[0.0, 0.0, 0.0], [2.0, 0.0, 0.0], [9.0, 9.0, 9.0]])
    yaw = np.radians([0.0, 40.0, 170.0])
    quats = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    database = RetrievalDatabase.build(raw, np.array([0.3, 0.0, 0.0]), positions, quats)
    query = np.array([[0.95, 0.25]])
    top, similarity, _ = database.neighbours(query, 2)
    assert sorted(top[0].tolist()) == [0, 1] and similarity[0, 0] >= similarity[0, 1]
    regression = Prediction(np.array([[4.0, 2.0, 0.0]]), np.array([[1.0, 0.0, 0.0, 0.0]]))
    fused = database.refine(regression, query, np.array([0.1]), Fusion(2, 0.25, 0.5))
    # by hand: neighbour mean position (1, 0, 0); orientations rolled by phase_n - 0.1 about the camera z,
    # which for these yaw-only quaternions adds to the yaw: 0 + 0.2 and 40 deg - 0.1 rad, mean of both
    looked_t = np.array([1.0, 0.0, 0.0])
    angles = np.array([0.3 - 0.1, np.radians(40.0) - 0.1])
    looked_yaw = angles.mean()
    assert np.allclose(fused.position[0], [4.0, 2.0, 0.0] + 0.25 * (looked_t - [4.0, 2.0, 0.0]))
    expected_yaw = 0.5 * looked_yaw  # half-way from the identity along the shortest arc
    expected = np.array([np.cos(expected_yaw / 2), 0.0, 0.0, np.sin(expected_yaw / 2)])
    assert geometry.orientation_error_deg(fused.quaternion, expected[None])[0] < 1e-6
    # weights 0 give the regression back, weights 1 the lookup
    assert np.allclose(fuse(regression, looked_t[None], expected[None], Fusion(1, 0.0, 0.0)).position,
                       regression.position)


def test_neighbours_weighed_by_similarity_at_the_fitted_temperature():
    """At a temperature the K neighbours' weights are a softmax of their similarities (by hand for two); the
    plain mean (temperature 0) would put the answer half-way, and a fit on frames lying a quarter of the way
    between two training frames chooses a temperature."""
    angles = np.radians([0.0, 10.0, 90.0])
    raw = np.stack([np.cos(angles), np.sin(angles)], axis=1)
    positions = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [5.0, 5.0, 5.0]])
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    database = RetrievalDatabase.build(raw, np.zeros(3), positions, quats)
    query = np.array([[np.cos(np.radians(2.5)), np.sin(np.radians(2.5))]])
    _, similarity, _ = database.neighbours(query, 2)
    weight_1 = 1.0 / (1.0 + np.exp((similarity[0, 0] - similarity[0, 1]) / 0.002))  # frame 1, the farther
    looked_t, _ = database.lookup(query, np.zeros(1), 2, temperature=0.002)
    assert np.allclose(looked_t[0], [weight_1, 0.0, 0.0]) and 0.0 < weight_1 < 0.5
    assert np.allclose(database.lookup(query, np.zeros(1), 2)[0][0], [0.5, 0.0, 0.0])
    # validation frames a quarter of the way from frame 0 to frame 1, and three quarters
    quarter = np.radians([2.5, 7.5])
    queries = np.stack([np.cos(quarter), np.sin(quarter)], axis=1)
    regression = Prediction(np.full((2, 3), 3.0), np.tile([1.0, 0.0, 0.0, 0.0], (2, 1)))
    fusion, report = fit_fusion(database, regression, queries, np.zeros(2), np.array([[0.25, 0, 0], [0.75, 0, 0]]),
                                regression.quaternion)
    assert fusion.neighbours >= 2 and fusion.temperature > 0 and fusion.position_weight == 1.0
    assert report["fused_position_m"] < 0.25  # what the nearest frame or the plain mean of two would err


def test_fit_fusion_trusts_what_answers_the_held_out_frames():
    rng = np.random.default_rng(1)
    train_desc = rng.normal(size=(40, 8))
    train_t = rng.uniform(-3, 3, size=(40, 3))
    train_q = np.tile([1.0, 0.0, 0.0, 0.0], (40, 1))
    database = RetrievalDatabase.build(train_desc, np.zeros(40), train_t, train_q)
    # validation frames are training frames seen again: the lookup is exact, the regression noisy
    pick = rng.integers(0, 40, size=15)
    noisy = Prediction(train_t[pick] + rng.normal(scale=0.5, size=(15, 3)),
                       roll_quaternions(train_q[pick], rng.normal(scale=0.3, size=15)))
    fusion, report = fit_fusion(database, noisy, train_desc[pick] + 1e-3, np.zeros(15), train_t[pick],
                                train_q[pick])
    assert fusion.neighbours == 1 and fusion.position_weight == 1.0 and fusion.orientation_weight == 1.0
    assert report["fused_position_m"] < 1e-6 < report["regression_position_m"]
    # descriptors that say nothing: the exact regression keeps all the weight
    exact = Prediction(train_t[pick], train_q[pick])
    fusion, _ = fit_fusion(database, exact, rng.normal(size=(15, 8)), np.zeros(15), train_t[pick], train_q[pick])
    assert fusion.position_weight == 0.0 and fusion.orientation_weight == 0.0


def test_fit_fusion_weighs_regression_and_lookup_by_their_validation_errors():
    """A lookup half a metre off and a regression a metre off the other way: the lookup's weight is the
    inverse-variance one, 1 / (1 + 0.5^2) = 0.8 (the fused median over the grid would take 0.7, where these
    two errors happen to cancel), and the fused pose errs less than either."""
    truth = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [3.0, 3.0, 0.0], [6.0, 0.0, 0.0]])
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (5, 1))
    database = RetrievalDatabase.build(np.eye(5), np.zeros(5), truth + [0.5, 0.0, 0.0], identity)
    regression = Prediction(truth - [1.0, 0.0, 0.0], identity)
    fusion, report = fit_fusion(database, regression, np.eye(5), np.zeros(5), truth, identity, neighbour_choices=(1,),
                                weights=INDEPENDENT)
    assert (fusion.neighbours, fusion.position_weight, fusion.orientation_weight) == (1, 0.8, 0.0)
    assert abs(report["fused_position_m"] - 0.2) < 1e-6


def same_way_errors():
    """Five places whose regression errs 1 m and 10 deg and whose lookup errs 1.2 m and 12 deg the same way:
    (database, regression, true positions, true quaternions)."""
    truth = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [0.0, 3.0, 0.0], [3.0, 3.0, 0.0], [6.0, 0.0, 0.0]])
    off = np.array([1.0, 0.0, 0.0])
    truth_q = np.tile([1.0, 0.0, 0.0, 0.0], (5, 1))
    database = RetrievalDatabase.build(np.eye(5), np.zeros(5), truth + 1.2 * off,
                                       roll_quaternions(truth_q, np.full(5, np.radians(12.0))))
    regression = Prediction(truth + off, roll_quaternions(truth_q, np.full(5, np.radians(10.0))))
    return database, regression, truth, truth_q


def test_fit_fusion_keeps_its_weights_where_they_do_not_beat_the_regression():
    """Regression a metre and 10 deg off, the lookup 1.2 m and 12 deg off the same way: blending them raises the
    validation medians, yet the inverse-variance weights, 1 / (1 + 1.2^2) = 0.4 on the grid, stand. A fit that
    fell back to the regression alone there (weights 0) switched on a few dozen frames' noise
    (docs/retrieval.md, "The fusion rule")."""
    database, regression, truth, truth_q = same_way_errors()
    fusion, report = fit_fusion(database, regression, np.eye(5), np.zeros(5), truth, truth_q, neighbour_choices=(1,),
                                weights=INDEPENDENT)
    assert (fusion.position_weight, fusion.orientation_weight) == (0.4, 0.4)
    assert abs(report["fused_position_m"] - 1.08) < 1e-6 and abs(report["fused_orientation_deg"] - 10.8) < 1e-6
    assert abs(report["regression_position_m"] - 1.0) < 1e-6


def test_correlated_fusion_weights_follow_the_direction_of_the_errors():
    """The cases above with weights=CORRELATED (the default): a lookup erring the regression's way (1.2 m and
    12 deg beyond its 1 m and 10 deg) gets nothing, where the independent rule gave it 0.4; one erring the
    other way (+0.5 m against -1 m) gets sum a.(a - b) / sum |a - b|^2 = 1.5 / 2.25 = 0.67, 0.7 on the grid,
    and the fused pose errs 0.05 m; a frame whose lookup is 40 m off (above TRIM_QUANTILE) does not move the
    weight."""
    database, regression, truth, truth_q = same_way_errors()
    fusion, report = fit_fusion(database, regression, np.eye(5), np.zeros(5), truth, truth_q, neighbour_choices=(1,),
                                weights=CORRELATED)
    assert (fusion.position_weight, fusion.orientation_weight) == (0.0, 0.0)
    assert abs(report["fused_position_m"] - 1.0) < 1e-6 and abs(report["fused_orientation_deg"] - 10.0) < 1e-6
    truth = np.concatenate([truth, truth + [0.0, 0.0, 2.0]])
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (10, 1))
    stored = truth + [0.5, 0.0, 0.0]
    stored[7] = truth[7] + [40.0, 0.0, 0.0]
    database = RetrievalDatabase.build(np.eye(10), np.zeros(10), stored, identity)
    regression = Prediction(truth - [1.0, 0.0, 0.0], identity)
    fusion, report = fit_fusion(database, regression, np.eye(10), np.zeros(10), truth, identity,
                                neighbour_choices=(1,), weights=CORRELATED)
    assert (fusion.position_weight, fusion.orientation_weight) == (0.7, 0.0)
    assert abs(report["fused_position_m"] - 0.05) < 1e-6
    with pytest.raises(ValueError, match="fusion weights must be one of correlated, independent"):
        fit_fusion(database, regression, np.eye(10), np.zeros(10), truth, identity, weights="median")


def test_a_query_rolled_past_the_limit_takes_the_rolled_rule():
    """Three queries that look most like frame 0, then frame 1: at its phase, rolled 1 rad (57 deg) from it, and
    at 6.18 rad (0.1 rad from 0, not 354 deg). The first and last are fused by the training roll's rule (the
    nearest frame, position weight 0.2, orientation 0), the second by the rolled rule (the mean of two frames,
    0.8, and their orientation rolled by -1 rad). Given a fusion, every query takes it."""
    angles = np.radians([0.0, 10.0, 90.0])
    database = RetrievalDatabase.build(np.stack([np.cos(angles), np.sin(angles)], axis=1), np.zeros(3),
                                       np.array([[0.0, 0, 0], [1.0, 0, 0], [5.0, 5, 5]]),
                                       np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    database.fusion, database.rolled_fusion = Fusion(1, 0.2, 0.0), Fusion(2, 0.8, 1.0)
    queries = np.tile([np.cos(np.radians(2.0)), np.sin(np.radians(2.0))], (3, 1))
    phases = np.array([0.0, 1.0, 2 * np.pi - 0.1])
    assert np.allclose(database.relative_roll_deg(queries, phases), [0.0, np.degrees(1.0), np.degrees(0.1)])
    identity = np.tile([1.0, 0.0, 0.0, 0.0], (3, 1))
    regression = Prediction(np.tile([2.0, 0.0, 0.0], (3, 1)), identity)
    refined = database.refine(regression, queries, phases)
    assert np.allclose(refined.position[:, 0], [1.6, 2.0 + 0.8 * (0.5 - 2.0), 1.6])
    expected = np.stack([identity[0], roll_quaternions(identity[1], -1.0), identity[2]])
    assert geometry.orientation_error_deg(refined.quaternion, expected).max() < 1e-6
    assert np.allclose(database.refine(regression, queries, phases, Fusion(1, 0.5, 0.0)).position[:, 0], 1.0)
    # a similarity floor above the queries' (0.963 once the keys are projected) keeps the rolled one on the
    # plain rule
    assert database.neighbours(queries, 1)[1][:, 0] == pytest.approx(0.963, abs=1e-3)
    database.rolled_min_similarity = 0.95
    assert database.rolled_queries(queries, phases).tolist() == [False, True, False]
    database.rolled_min_similarity = 0.97
    assert database.rolled_queries(queries, phases).tolist() == [False, False, False]
    assert np.allclose(database.refine(regression, queries, phases).position[:, 0], 1.6)
    database.rolled_min_similarity = -np.inf
    database.rolled_fusion = None
    assert np.allclose(database.refine(regression, queries, phases).position[:, 0], 1.6)


def test_a_lookup_past_the_gate_leaves_the_query_to_its_regression():
    """Three queries that look most like frame 0 (at the origin, upright): the first regressed upright 2 m
    away, fused halfway by the plain rule; the second rolled 1 rad from it, so the rolled rule's lookup (rolled
    by -1 rad, 57 deg from the upright regression) answers its orientation whatever the gate; the third
    regressed 60 deg off about x, past the 45 deg gate, answered by its regression alone, as the rule weighs the
    lookup's orientation at 0.5; a rule weighing it at 0.6 answers it by the neighbour alone instead. Without the
    gate the third is fused too."""
    angles = np.radians([0.0, 10.0, 90.0])
    database = RetrievalDatabase.build(np.stack([np.cos(angles), np.sin(angles)], axis=1), np.zeros(3),
                                       np.array([[0.0, 0, 0], [1.0, 0, 0], [5.0, 5, 5]]),
                                       np.tile([1.0, 0.0, 0.0, 0.0], (3, 1)))
    database.fusion, database.rolled_fusion = Fusion(1, 0.5, 0.5), Fusion(2, 0.8, 1.0)
    database.lookup_gate_deg = LOOKUP_GATE_DEG
    queries = np.tile([np.cos(np.radians(2.0)), np.sin(np.radians(2.0))], (3, 1))
    phases = np.array([0.0, 1.0, 0.0])
    tilted = geometry.quaternion_from_axis_angle(np.array([1.0, 0.0, 0.0]), np.radians(60.0))
    regression = Prediction(np.tile([2.0, 0.0, 0.0], (3, 1)),
                            np.stack([[1.0, 0.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.0], tilted]))
    refined = database.refine(regression, queries, phases)
    assert np.allclose(refined.position[:, 0], [1.0, 2.0 + 0.8 * (0.5 - 2.0), 2.0])
    assert geometry.orientation_error_deg(refined.quaternion[1:2],
                                          roll_quaternions(np.array([1.0, 0, 0, 0]), -1.0)[None]).max() < 1e-6
    assert geometry.orientation_error_deg(refined.quaternion[2:], tilted[None]).max() < 1e-6
    assert "one answer alone past 45 deg of disagreement" in database.describe()
    database.fusion = Fusion(1, 0.5, 0.6)
    trusted = database.refine(regression, queries, phases)
    assert np.allclose(trusted.position[2], [0.0, 0.0, 0.0]) and np.allclose(trusted.position[0], [1.0, 0.0, 0.0])
    assert geometry.orientation_error_deg(trusted.quaternion[2:], np.array([[1.0, 0, 0, 0]])).max() < 1e-6
    database.fusion = Fusion(1, 0.5, 0.5)
    database.lookup_gate_deg = NO_GATE_DEG
    assert np.allclose(database.refine(regression, queries, phases).position[:, 0], [1.0, 0.8, 1.0])
    assert "disagreement" not in database.describe()


def test_the_rolled_rule_is_stored_and_a_file_without_one_stays_format_3():
    """A database with a rule for rolled queries is format 4 and reads back with it; without one it is written
    as format 3, which nodes from before the rolled rule read."""

    x = smooth_images(4).numpy()
    database = RetrievalDatabase.build(canonical_thumbnails(x, np.zeros(4))[:, 0], np.zeros(4),
                                       np.arange(12.0).reshape(4, 3), np.tile([1.0, 0, 0, 0], (4, 1)),
                                       keys=APPEARANCE)
    database.fusion = Fusion(2, 0.3, 0.5, 0.02)

    def stored_format(db):
        with np.load(io.BytesIO(base64.b64decode(db.to_text()))) as data:
            return int(data["format"])

    assert stored_format(database) == 3 and RetrievalDatabase.from_text(database.to_text()).rolled_fusion is None
    database.rolled_fusion = Fusion(4, 0.6, 0.8, 0.01)
    again = RetrievalDatabase.from_text(database.to_text())
    assert stored_format(database) == 4
    assert (again.fusion, again.rolled_fusion) == (database.fusion, database.rolled_fusion)
    assert isinstance(again.rolled_fusion.neighbours, int) and "past 30 deg of roll" in again.describe()
    database.rolled_min_similarity = -0.2  # a floor, even a negative one: format 7, refused by number before
    assert stored_format(database) == 7 and RetrievalDatabase.from_text(database.to_text()).rolled_min_similarity \
        == pytest.approx(-0.2)
    database.rolled_fusion = None  # without the rule no floor is written: the format of the contents
    assert stored_format(database) == 3
    assert RetrievalDatabase.from_text(database.to_text()).rolled_min_similarity == -np.inf
    database.rolled_fusion, database.rolled_min_similarity = Fusion(4, 0.6, 0.8, 0.01), 1.5
    with pytest.raises(ValueError, match="rolled similarity floor"):
        RetrievalDatabase.from_text(database.to_text())
    database.rolled_fusion, database.rolled_min_similarity = None, -np.inf
    database.lookup_gate_deg = 40.0  # a gate: format 10, which nodes before it refuse by number
    assert stored_format(database) == 10 and RetrievalDatabase.from_text(database.to_text()).lookup_gate_deg == 40.0
    database.lookup_gate_deg = NO_GATE_DEG
    assert stored_format(database) == 3 and RetrievalDatabase.from_text(database.to_text()).lookup_gate_deg == 180.0
    for broken in (0.0, -5.0):
        database.lookup_gate_deg = broken
        with pytest.raises(ValueError, match="lookup gate"):
            RetrievalDatabase.from_text(database.to_text())


def test_mean_quaternion_ignores_the_sign():
    q = np.array([[[1.0, 0.0, 0.0, 0.0], [-1.0, 0.0, 0.0, 0.0]]])
    assert np.allclose(mean_quaternion(q), [[1.0, 0.0, 0.0, 0.0]])


def tiny_payload():
    torch.manual_seed(0)
    config = ModelConfig(group_order=8, width=0.125, mlp_dims=(16, 16), head="equivariant")
    return {"model_config": config.to_dict(), "model": model_state(EPoseNet(config)),
            "preprocessing": {"image_size": 36, "crop_size": 33}, "data_summary": {}}


@pytest.fixture(scope="module")
def onnx_with_retrieval(tmp_path_factory):
    """A tiny model's ONNX file whose database is its own description of four frames."""
    payload = tiny_payload()
    path = tmp_path_factory.mktemp("retrieval") / "model.onnx"
    model, preprocessing = model_from_checkpoint(payload)
    dense = TorchPoseModel(model.export(), preprocessing, {})
    torch.manual_seed(1)
    images = torch.rand(4, 3, 33, 33).numpy()
    values = dense.run(images)
    rng = np.random.default_rng(2)
    quats = geometry.canonical_quaternion(rng.normal(size=(4, 4)))
    database = RetrievalDatabase.build(values["descriptor"], values["roll_phase"], rng.normal(size=(4, 3)),
                                       quats / np.linalg.norm(quats, axis=1, keepdims=True))
    database.fusion = Fusion(1, 1.0, 1.0)
    save_onnx(payload, path, database)
    return path, images, values, database


def test_onnx_and_torch_agree_on_the_descriptor_and_the_file_answers_the_lookup(onnx_with_retrieval):
    path, images, values, database = onnx_with_retrieval
    model = OnnxPoseModel(path)
    got = model.run(images)
    assert np.abs(got["descriptor"] - values["descriptor"]).max() < 1e-4
    assert np.abs(np.angle(np.exp(1j * (got["roll_phase"] - values["roll_phase"])))).max() < 1e-4
    assert model.metadata["retrieval"] == {"frames": 4, "keys": "learned", "fusion": Fusion(1, 1.0, 1.0).to_dict()}
    variants = model.predict_variants(images)
    assert set(variants) == {REGRESSION, LOOKUP, REFINED}
    # each frame finds itself: weights 1 answer the stored ground truth
    assert np.allclose(model.predict(images).position, database.positions, atol=1e-5)
    assert np.allclose(variants[REGRESSION].position, values["position"], atol=1e-4)
    model.refine = False
    assert np.allclose(model.predict(images).position, values["position"], atol=1e-4)


def test_an_onnx_file_with_appearance_keys_finds_each_frame_and_keeps_its_key_kind(tmp_path):
    payload = tiny_payload()
    model, preprocessing = model_from_checkpoint(payload)
    images = torch.nn.functional.interpolate(torch.rand(5, 3, 6, 6), size=(33, 33), mode="bilinear").numpy()
    values = TorchPoseModel(model.export(), preprocessing, {}).run(images)
    quats = np.tile([1.0, 0.0, 0.0, 0.0], (5, 1))
    positions = np.arange(15.0).reshape(5, 3)
    database = RetrievalDatabase.build(canonical_thumbnails(images, values["roll_phase"])[:, 0],
                                       values["roll_phase"], positions, quats, keys=APPEARANCE)
    database.fusion = Fusion(1, 1.0, 1.0)
    save_onnx(payload, tmp_path / "model.onnx", database)
    loaded = OnnxPoseModel(tmp_path / "model.onnx")
    assert loaded.retrieval.keys == APPEARANCE
    assert loaded.retrieval.query_offsets_deg == database.query_offsets_deg
    assert np.allclose(loaded.predict(images).position, positions, atol=1e-5)
    assert RetrievalDatabase.from_text(database.to_text()).keys == APPEARANCE


def test_a_square_keyed_file_keys_the_frames_centred_square_and_refuses_a_batch_without_it(tmp_path):
    from eposenet_core.runtime.retrieval import SQUARE_FORMAT, SQUARE_VIEW

    payload = {**tiny_payload(), "preprocessing": {"image_size": 48, "crop_size": 33}}
    model, preprocessing = model_from_checkpoint(payload)
    # five 48x64 frames alike inside the network's 33 px crop and different around it
    torch.manual_seed(3)
    smooth = torch.nn.functional.interpolate(torch.rand(6, 3, 6, 8), size=(48, 64), mode="bilinear")
    smooth[1:, :, 7:40, 15:48] = smooth[0, :, 7:40, 15:48]
    frames = [np.ascontiguousarray((255 * f.permute(1, 2, 0).numpy()).astype(np.uint8)) for f in smooth[1:]]
    batch, views = (np.concatenate(parts) for parts in zip(*map(preprocessing.for_inference_with_view, frames)))
    assert batch.shape[2:] == (33, 33) and views.shape[2:] == (48, 48)
    phases = TorchPoseModel(model.export(), preprocessing, {}).run(batch)["roll_phase"]
    positions, upright = np.arange(15.0).reshape(5, 3), np.tile([1.0, 0.0, 0.0, 0.0], (5, 1))
    database = RetrievalDatabase.build(canonical_thumbnails(views, phases)[:, 0], phases, positions, upright,
                                       keys=APPEARANCE, key_view=SQUARE_VIEW)
    database.fusion = Fusion(1, 1.0, 1.0)
    save_onnx(payload, tmp_path / "model.onnx", database)
    loaded = OnnxPoseModel(tmp_path / "model.onnx")
    assert loaded.retrieval.key_view == SQUARE_VIEW and loaded.metadata["retrieval"]["keys"] == APPEARANCE
    assert np.allclose(loaded.predict(batch, views).position, positions, atol=1e-5)  # each frame finds itself
    with pytest.raises(ValueError, match="centred square"):
        loaded.predict(batch)
    # keyed by their crops, the frames cannot be told apart: the lookup answers one frame for all
    crop_keys = canonical_thumbnails(batch, phases)[:, 0]
    assert np.abs(crop_keys - crop_keys[:1]).max() < 1e-5
    with np.load(io.BytesIO(base64.b64decode(database.to_text()))) as stored:
        assert int(stored["format"]) == SQUARE_FORMAT and str(stored["key_view"]) == SQUARE_VIEW
    crop_database = RetrievalDatabase.build(crop_keys, phases, positions, upright, keys=APPEARANCE)
    with np.load(io.BytesIO(base64.b64decode(crop_database.to_text()))) as stored:
        assert int(stored["format"]) < SQUARE_FORMAT and "key_view" not in stored.files  # older nodes read it
    assert RetrievalDatabase.from_text(crop_database.to_text()).key_view == "crop"


def test_the_built_database_holds_the_training_frames_alone_at_their_own_phase():
    """build_database as export runs it: the training frames, each found again by its own query keys at offset 0
    with similarity 1; a validation frame is new to it, as every fit on it assumed (docs/retrieval.md, "The
    database": held-out frames in it made the lookup worse on new routes)."""
    from eposenet_core.data.datasets.base import held_out_split
    from eposenet_core.data.datasets.synthetic import SyntheticDataset
    from eposenet_core.data.synthetic_scene import SyntheticSpec
    from eposenet_core.evaluation.inference import describe_dataset
    from eposenet_core.evaluation.training_descriptors import build_database

    payload = tiny_payload()
    model, preprocessing = model_from_checkpoint(payload)
    dense = TorchPoseModel(model.export(), preprocessing, {})
    train, val = held_out_split(SyntheticDataset(SyntheticSpec(seed=4, width=48, height=36, train_frames=24),
                                                 "train"), 0.25)
    database, report = build_database(dense, train, val)
    assert database.keys == APPEARANCE and len(database) == len(train)
    assert np.allclose(database.positions, train.positions)
    assert database.widening is None and set(report) >= {"fused_position_m", "regression_position_m"}
    _, queries, _ = describe_dataset(dense, val, appearance_offsets=database.query_offsets_deg)
    _, similarity, _ = database.neighbours(queries, 1)
    assert similarity.max() < 0.999  # no validation frame finds itself
    for view in KEY_VIEWS:  # training frames keyed as queries of their own view find themselves too
        keyed, _ = build_database(dense, train, val, key_view=view, rolled_rule=False)
        _, queries, _ = describe_dataset(dense, train, appearance_offsets=keyed.query_offsets_deg, key_view=view)
        top, similarity, _ = keyed.neighbours(queries, 1)
        assert top[:, 0].tolist() == list(range(len(train))) and similarity.min() > 0.999, view


def test_export_fits_a_rule_for_rolled_queries_only_for_a_head_with_a_phase():
    """build_database rolls the validation frames (RolledFrames: at 0 deg the centred crop, labels rolled with
    the image) and fits the rolled rule on those past ROLLED_DEG, unless told not to; the mlp head, without a
    phase, gets none."""
    from eposenet_core.data.datasets.base import held_out_split
    from eposenet_core.data.datasets.synthetic import SyntheticDataset
    from eposenet_core.data.synthetic_scene import SyntheticSpec
    from eposenet_core.data.training_frames import RolledFrames, TrainingFrames
    from eposenet_core.evaluation.inference import describe_dataset
    from eposenet_core.evaluation.training_descriptors import build_database

    train, val = held_out_split(SyntheticDataset(SyntheticSpec(seed=4, width=48, height=36, train_frames=40),
                                                 "train"), 0.4)
    payload = tiny_payload()
    model, preprocessing = model_from_checkpoint(payload)
    rolled = RolledFrames(val, preprocessing, [0.0, 90.0] + [0.0] * (len(val) - 2))
    plain = TrainingFrames(val, preprocessing, random_crop=False)
    # rolling a square crop by 90 deg counter-clockwise is np.rot90 of it, as displayed (rows downwards)
    assert torch.equal(rolled[0][0], plain[0][0])
    assert np.allclose(rolled[1][0].numpy(), np.rot90(plain[1][0].numpy(), 1, axes=(1, 2)), atol=1e-5)
    assert np.allclose(rolled[1][2].numpy(), rolled_quaternion(val.quaternions[1], 90.0), atol=1e-6)
    dense = TorchPoseModel(model.export(), preprocessing, {})
    database, _ = build_database(dense, train, val)
    assert database.rolled_fusion is not None and database.rolled_fusion.neighbours >= 1
    # the floor: the lower quartile of the validation frames' nearest similarity among the training frames, the
    # database's only frames
    assert len(database) == len(train)
    regression, keys, phases = describe_dataset(dense, val, appearance_offsets=database.query_offsets_deg,
                                                key_view=database.key_view)
    nearest = database.neighbours(keys, 1)[1][:, 0].astype(np.float64)
    assert database.rolled_min_similarity == pytest.approx(np.quantile(nearest, 0.25))
    assert np.mean(nearest >= database.rolled_min_similarity) >= 0.75
    # --fusion-weights reaches the fit of the training roll's rule (independent: the default is correlated), and
    # --lookup-gate the database
    independent = fit_fusion(database, regression, keys, phases, val.positions, val.quaternions,
                             weights=INDEPENDENT)[0]
    assert build_database(dense, train, val, fusion_weights=INDEPENDENT)[0].fusion == independent
    assert database.lookup_gate_deg == LOOKUP_GATE_DEG
    assert build_database(dense, train, val, lookup_gate_deg=NO_GATE_DEG)[0].lookup_gate_deg == NO_GATE_DEG
    with pytest.raises(ValueError, match="the lookup gate must lie in"):
        build_database(dense, train, val, lookup_gate_deg=0.0)
    assert build_database(dense, train, val, rolled_rule=False)[0].rolled_fusion is None  # --no-rolled-rule
    payload["model_config"] = {**payload["model_config"], "head": "mlp"}
    torch.manual_seed(0)
    payload["model"] = model_state(EPoseNet(ModelConfig.from_dict(payload["model_config"])))
    model, preprocessing = model_from_checkpoint(payload)
    assert build_database(TorchPoseModel(model.export(), preprocessing, {}), train, val)[0].rolled_fusion is None


def test_database_formats_old_and_new():
    """A learned-key database without a widening is written in the first format (no new entries), which the
    nodes before appearance keys read; a newer format than this eposenet knows is refused by name."""

    learned = RetrievalDatabase.build(np.eye(3), np.zeros(3), np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)))
    with np.load(io.BytesIO(base64.b64decode(learned.to_text()))) as data:
        assert set(data.files) == {"mean", "projection", "descriptors", "positions", "quaternions", "phases",
                                   "fusion"}
    buffer = io.BytesIO()
    with np.load(io.BytesIO(base64.b64decode(learned.to_text()))) as data:
        np.savez_compressed(buffer, **{k: data[k] for k in data.files}, format=np.array(99))
    with pytest.raises(ValueError, match="newer eposenet"):
        RetrievalDatabase.from_text(base64.b64encode(buffer.getvalue()).decode("ascii"))


def test_a_database_of_format_2_with_12_px_keys_still_answers():
    """Files exported before the 16 px keys and the fusion temperature hold 12 px appearance keys and a fusion
    of three numbers: they are read as such, and their queries are keyed at 12 px."""

    x = smooth_images(4).numpy()
    old = RetrievalDatabase.build(canonical_thumbnails(x, np.zeros(4), side=12)[:, 0], np.zeros(4),
                                  np.arange(12.0).reshape(4, 3), np.tile([1.0, 0, 0, 0], (4, 1)), keys=APPEARANCE)
    buffer = io.BytesIO()
    with np.load(io.BytesIO(base64.b64decode(old.to_text()))) as data:
        parts = {k: data[k] for k in data.files}
    parts.update(format=np.array(2), fusion=parts["fusion"][:3])
    np.savez_compressed(buffer, **parts)
    database = RetrievalDatabase.from_text(base64.b64encode(buffer.getvalue()).decode("ascii"))
    assert database.fusion == Fusion(1, 1.0, 1.0, 0.0)
    queries = database.query_keys(None, np.zeros(4), x)
    assert queries.shape == (4, len(QUERY_OFFSETS_DEG), 3 * 12 * 12)
    assert database.neighbours(queries, 1)[0][:, 0].tolist() == [0, 1, 2, 3]
    parts.update(projection=parts["projection"][:-1])  # 431 rows: no square thumbnail's key
    buffer = io.BytesIO()
    np.savez_compressed(buffer, **parts)
    with pytest.raises(ValueError, match="inconsistent"):
        RetrievalDatabase.from_text(base64.b64encode(buffer.getvalue()).decode("ascii"))


def test_a_damaged_database_is_refused_with_one_line(onnx_with_retrieval, tmp_path):
    path = onnx_with_retrieval[0]
    graph = onnx.load(str(path))
    for entry in graph.metadata_props:
        if entry.key == RETRIEVAL_KEY:
            entry.value = entry.value[: len(entry.value) // 2]
    broken = tmp_path / "broken.onnx"
    onnx.save(graph, str(broken))
    with pytest.raises(CheckpointError, match="retrieval data in the model file is damaged"):
        OnnxPoseModel(broken)


def test_a_file_exported_before_retrieval_keeps_working(tmp_path):
    """No descriptor outputs and no database: the regression, as before."""
    import json

    payload = tiny_payload()
    model, _ = model_from_checkpoint(payload)
    path = tmp_path / "old.onnx"
    export_onnx_graph(model.export(described=False), 33, path, described=False)
    graph = onnx.load(str(path))
    entry = graph.metadata_props.add()
    entry.key, entry.value = METADATA_KEY, json.dumps({"preprocessing": payload["preprocessing"]})
    onnx.save(graph, str(path))
    old = OnnxPoseModel(path)
    x = torch.rand(2, 3, 33, 33)
    with torch.no_grad():
        t_ref, q_ref = model(x)
    assert old.retrieval is None and set(old.predict_variants(x.numpy())) == {REGRESSION}
    prediction = old.predict(x.numpy())
    assert np.allclose(prediction.position, t_ref.numpy(), atol=1e-4)
    assert np.allclose(prediction.quaternion, q_ref.numpy(), atol=1e-4)


def test_a_checkpoint_answers_the_regression(tmp_path):
    """Checkpoints carry no database: loading one gives the regression, with the descriptor outputs."""
    from eposenet_core.runtime.checkpoint import save_checkpoint

    save_checkpoint(tmp_path / "best.ckpt", tiny_payload())
    model = load_torch_model(tmp_path)
    values = model.run(torch.rand(1, 3, 33, 33).numpy())
    assert model.retrieval is None and {"descriptor", "roll_phase"} <= set(values)
