"""The refined pose's sigma: widened by the regression-retrieval disagreement and the frame's dissimilarity to the
training frames, calibrated, stored, refused broken."""
import base64
import io
from dataclasses import replace

import numpy as np
import pytest

from eposenet_core.runtime.disagreement import SigmaWidening, disagreement, fit_widening
from eposenet_core.runtime.retrieval import (BINNED_FORMAT, COVARIANCE_FORMAT, FLOOR_FORMAT, PLANAR_FORMAT,
                                             SQUARE_FORMAT, Fusion, RetrievalDatabase)
from eposenet_core.runtime.uncertainty import CovarianceFit, SigmaBins, chi3_radius, coverage, gaussian_nll
from eposenet_core.runtime.vocabulary import Prediction


def gaussian_errors(scale: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """Norms of isotropic 3-D Gaussian errors of per-frame ``scale``."""
    return np.linalg.norm(rng.normal(size=(len(scale), 3)), axis=1) * scale


def test_a_known_disagreement_weight_is_found_and_covers_its_level():
    rng = np.random.default_rng(0)
    frames = 4000
    sigma = np.full((frames, 2), 0.1)
    spread = rng.exponential(0.5, size=(frames, 2))  # most frames agree, a few disagree a lot
    truth = np.sqrt(sigma ** 2 + (2.0 * spread) ** 2)  # weight 2 on both axes
    errors = np.stack([gaussian_errors(truth[:, a], rng) for a in (0, 1)], axis=1)
    widening = fit_widening(sigma, spread, errors)
    assert widening.position_weight == 2.0 and widening.orientation_weight == 2.0
    assert widening.position_factor == pytest.approx(1.0, abs=0.08)
    # Gaussian errors: the variance-matched sigma is about the 95%-quantile one, its 6-D 95% threshold chi's
    assert widening.covariance.variance_ratio == pytest.approx((1.0, 1.0), abs=0.08)
    assert widening.covariance.threshold("pose", 0.95) == pytest.approx(3.548, rel=0.05)
    fresh = np.stack([gaussian_errors(truth[:, a], rng) for a in (0, 1)], axis=1)
    widened = widening.widened(sigma, spread)
    assert coverage(fresh[:, 0], widened[:, 0], chi3_radius(0.95)) == pytest.approx(0.95, abs=0.015)
    # the check can fail: the network's sigma alone, rescaled to the same level, fits the errors worse
    unwidened = SigmaWidening(0.0, 0.0, widening.position_factor, widening.orientation_factor, frames)
    assert gaussian_nll(fresh[:, 0], unwidened.widened(sigma, spread)[:, 0]) > \
        gaussian_nll(fresh[:, 0], widened[:, 0]) + 0.3


def test_a_calibration_split_keeps_the_weights_and_rescales_the_factors_on_its_own_frames():
    """Weights fitted on frames whose errors are twice those of the calibration frames: calibrated on the latter,
    the factors halve, the weights stay, and the 95% ball covers the calibration frames' level."""
    from eposenet_core.runtime.disagreement import calibrated_widening

    rng = np.random.default_rng(2)
    sigma, spread = np.full((2000, 2), 0.1), rng.exponential(0.5, size=(2000, 2))
    truth = np.sqrt(sigma ** 2 + (2.0 * spread) ** 2)
    errors = np.stack([gaussian_errors(truth[:, a], rng) for a in (0, 1)], axis=1)
    fitted = fit_widening(sigma, spread, 2.0 * errors)
    calibrated = calibrated_widening(fitted, sigma, spread, errors)
    assert (calibrated.position_weight, calibrated.orientation_weight) == (fitted.position_weight,
                                                                           fitted.orientation_weight)
    assert calibrated.position_factor == pytest.approx(fitted.position_factor / 2, rel=0.1)
    assert calibrated.frames == 2000 and calibrated.covariance is not None
    widened = calibrated.widened(sigma, spread)
    assert coverage(errors[:, 0], widened[:, 0], chi3_radius(0.95)) == pytest.approx(0.95, abs=0.01)
    assert coverage(errors[:, 0], fitted.widened(sigma, spread)[:, 0], chi3_radius(0.95)) > 0.99  # not rescaled


def test_export_calibrates_the_widening_on_the_calibration_frames_and_keys_neither_held_out_set():
    """build_database with calibration frames: the weights are those the validation frames fit, the factors
    those the calibration frames give, and the database holds the training frames alone, as every fit saw it."""
    from conftest import tiny_payload

    from eposenet_core.data.datasets.base import calibration_split, held_out_split
    from eposenet_core.data.datasets.synthetic import SyntheticDataset
    from eposenet_core.data.synthetic_scene import SyntheticSpec
    from eposenet_core.evaluation.inference import describe_dataset
    from eposenet_core.evaluation.training_descriptors import build_database, refined_terms
    from eposenet_core.runtime.disagreement import calibrated_widening
    from eposenet_core.runtime.model_files import TorchPoseModel, model_from_checkpoint

    model, preprocessing = model_from_checkpoint(tiny_payload(uncertainty=True))
    dense = TorchPoseModel(model.export(), preprocessing, {})
    train, val = held_out_split(SyntheticDataset(SyntheticSpec(seed=4, width=48, height=36, train_frames=48),
                                                 "train"), 0.2)
    train, calibration = calibration_split(train, 12)
    plain, _ = build_database(dense, train, val, rolled_rule=False)
    database, _ = build_database(dense, train, val, rolled_rule=False, calibration=calibration)
    assert len(database) == len(plain) == len(train) and np.allclose(database.positions, train.positions)
    assert database.widening.frames == len(calibration) and plain.widening.frames == len(val)
    assert database.widening.position_weight == plain.widening.position_weight
    regression, keys, phases = describe_dataset(dense, calibration, appearance_offsets=database.query_offsets_deg,
                                                key_view=database.key_view)
    expected = calibrated_widening(plain.widening, regression.sigma,
                                   *refined_terms(plain, regression, keys, phases,
                                                  (calibration.positions, calibration.quaternions)))
    assert database.widening.position_factor == pytest.approx(expected.position_factor, rel=1e-6)
    assert database.widening.position_factor != pytest.approx(plain.widening.position_factor, rel=1e-3)


def test_export_calibrates_sigma_bins_on_the_calibration_frames_and_refuses_what_it_cannot_bin():
    """build_database with sigma bins: the bins are those the calibration frames' own terms give; more bins
    than the calibration frames fill, or a model without sigma, is a ValueError that says so."""
    from conftest import tiny_payload

    from eposenet_core.data.datasets.base import calibration_split, held_out_split
    from eposenet_core.data.datasets.synthetic import SyntheticDataset
    from eposenet_core.data.synthetic_scene import SyntheticSpec
    from eposenet_core.evaluation.inference import describe_dataset
    from eposenet_core.evaluation.training_descriptors import build_database, refined_terms
    from eposenet_core.runtime.disagreement import calibrated_widening
    from eposenet_core.runtime.model_files import TorchPoseModel, model_from_checkpoint

    model, preprocessing = model_from_checkpoint(tiny_payload(uncertainty=True))
    dense = TorchPoseModel(model.export(), preprocessing, {})
    train, val = held_out_split(SyntheticDataset(SyntheticSpec(seed=4, width=48, height=36, train_frames=110),
                                                 "train"), 0.2)
    train, calibration = calibration_split(train, 40)
    database, _ = build_database(dense, train, val, rolled_rule=False, calibration=calibration, sigma_bins=2)
    regression, keys, phases = describe_dataset(dense, calibration, appearance_offsets=database.query_offsets_deg,
                                                key_view=database.key_view)
    expected = calibrated_widening(database.widening, regression.sigma,
                                   *refined_terms(database, regression, keys, phases,
                                                  (calibration.positions, calibration.quaternions)), bins=2)
    assert database.widening.bins is not None and database.widening.bins == expected.bins
    frames, smallest = len(calibration), len(calibration) // 3
    with pytest.raises(ValueError, match=f"{frames} calibration frames leave {smallest} in the smallest of 3"):
        build_database(dense, train, val, rolled_rule=False, calibration=calibration, sigma_bins=3)
    certain, _ = model_from_checkpoint(tiny_payload())
    with pytest.raises(ValueError, match="this model predicts none"):
        build_database(TorchPoseModel(certain.export(), preprocessing, {}), train, val, rolled_rule=False,
                       calibration=calibration, sigma_bins=2)


def test_weights_fitted_on_rolled_frames_too_cover_them_and_factors_from_the_plain_keep_their_level():
    """Plain frames err as the network's sigma says; rolled ones, far from their neighbours, err with the
    disagreement (weight 2). Weights fitted on the plain frames alone leave the rolled ones uncovered; fitted
    on both (the export's rule) they cover most, and factors calibrated on the plain frames keep theirs at 95%."""
    from eposenet_core.runtime.disagreement import calibrated_widening

    rng = np.random.default_rng(3)
    sigma = np.full((3000, 2), 0.1)
    plain_spread, rolled_spread = rng.exponential(0.02, (3000, 2)), rng.exponential(0.5, (3000, 2))
    plain = np.stack([gaussian_errors(sigma[:, a], rng) for a in (0, 1)], axis=1)
    truth = np.sqrt(sigma ** 2 + (2.0 * rolled_spread) ** 2)
    rolled = np.stack([gaussian_errors(truth[:, a], rng) for a in (0, 1)], axis=1)
    radius = chi3_radius(0.95)
    alone = fit_widening(sigma, plain_spread, plain)
    weights = fit_widening(np.concatenate([sigma, sigma]), np.concatenate([plain_spread, rolled_spread]),
                           np.concatenate([plain, rolled]))
    both = calibrated_widening(weights, sigma, plain_spread, plain)
    for widening in (alone, both):
        assert coverage(plain[:, 0], widening.widened(sigma, plain_spread)[:, 0], radius) == pytest.approx(0.95,
                                                                                                           abs=0.01)
    covered = {name: coverage(rolled[:, 0], w.widened(sigma, rolled_spread)[:, 0], radius)
               for name, w in (("alone", alone), ("both", both))}
    assert both.position_weight >= 1.5 and covered["both"] > 0.8 and covered["alone"] < 0.5


def test_export_fits_the_widening_weights_on_plain_and_rolled_validation_frames():
    """build_database with a head that has a roll phase: the weights are those the validation frames and the
    same frames rolled fit together, the factors those the plain validation frames give."""
    import torch
    from conftest import TINY_CALIBRATION

    from eposenet_core.data.datasets.base import held_out_split
    from eposenet_core.data.datasets.synthetic import SyntheticDataset
    from eposenet_core.data.synthetic_scene import SyntheticSpec
    from eposenet_core.evaluation.inference import describe_dataset
    from eposenet_core.evaluation.training_descriptors import RolledValidation, build_database, refined_terms
    from eposenet_core.models.epose_net import EPoseNet, ModelConfig
    from eposenet_core.runtime.disagreement import calibrated_widening
    from eposenet_core.runtime.model_files import TorchPoseModel, model_from_checkpoint, model_state

    torch.manual_seed(0)
    config = ModelConfig(group_order=8, width=0.125, mlp_dims=(16, 16), head="equivariant", uncertainty=True)
    network = EPoseNet(config)
    with torch.no_grad():
        network.head.log_scale.weight.normal_(0.0, 2.0)
    model, preprocessing = model_from_checkpoint({
        "model_config": config.to_dict(), "model": model_state(network), "data_summary": {},
        "preprocessing": {"image_size": 36, "crop_size": 33}, "uncertainty_calibration": dict(TINY_CALIBRATION)})
    dense = TorchPoseModel(model.export(), preprocessing, {})
    train, val = held_out_split(SyntheticDataset(SyntheticSpec(seed=4, width=48, height=36, train_frames=48),
                                                 "train"), 0.3)
    database, _ = build_database(dense, train, val)
    assert np.any(database.phases != 0)  # a head with a roll phase: the rolled frames are described
    regression, keys, phases = describe_dataset(dense, val, appearance_offsets=database.query_offsets_deg,
                                                key_view=database.key_view)
    rolled = RolledValidation.describe(dense, database, val)
    plain_terms = refined_terms(database, regression, keys, phases, (val.positions, val.quaternions))
    rolled_terms = refined_terms(database, rolled.regression, rolled.keys, rolled.phases,
                                 (val.positions, rolled.quaternions))
    weights = fit_widening(np.concatenate([regression.sigma, rolled.regression.sigma]),
                           *[np.concatenate(pair) for pair in zip(plain_terms, rolled_terms)])
    expected = calibrated_widening(weights, regression.sigma, *plain_terms)
    assert database.widening.frames == len(val)
    for name in ("position_weight", "orientation_weight", "position_dissimilarity_weight", "position_factor",
                 "orientation_factor"):
        assert getattr(database.widening, name) == pytest.approx(getattr(expected, name), rel=1e-6), name


def test_a_known_dissimilarity_weight_is_found_beside_the_disagreement():
    """Errors that grow with how unlike the training frames a frame looks: the fit finds that weight (4 m and
    4 rad per unit of dissimilarity) beside the disagreement's (1), and without the term it fits worse."""
    rng = np.random.default_rng(1)
    frames = 4000
    sigma = np.full((frames, 2), 0.1)
    spread = rng.exponential(0.3, size=(frames, 2))
    unlike = rng.uniform(0.0, 0.5, size=frames)
    truth = np.sqrt(sigma ** 2 + spread ** 2 + (4.0 * unlike[:, None]) ** 2)
    errors = np.stack([gaussian_errors(truth[:, a], rng) for a in (0, 1)], axis=1)
    widening = fit_widening(sigma, spread, errors, unlike)
    assert (widening.position_weight, widening.position_dissimilarity_weight) == (1.0, 4.0)
    assert (widening.orientation_weight, widening.orientation_dissimilarity_weight) == (1.0, 4.0)
    fresh = np.stack([gaussian_errors(truth[:, a], rng) for a in (0, 1)], axis=1)
    without = fit_widening(sigma, spread, errors)
    assert without.position_dissimilarity_weight == 0.0
    assert gaussian_nll(fresh[:, 0], without.widened(sigma, spread)[:, 0]) > \
        gaussian_nll(fresh[:, 0], widening.widened(sigma, spread, unlike)[:, 0]) + 0.1


def test_the_refined_sigma_is_the_hand_computed_widening():
    raw = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.2]])
    positions = np.array([[3.0, 4.0, 0.0], [9.0, 9.0, 9.0], [-9.0, 0.0, 0.0]])
    yaw = np.radians([30.0, 0.0, 0.0])
    quats = np.stack([np.cos(yaw / 2), 0 * yaw, 0 * yaw, np.sin(yaw / 2)], axis=1)
    database = RetrievalDatabase.build(raw, np.zeros(3), positions, quats)
    database.widening = SigmaWidening(0.5, 2.0, 1.5, 3.0, 40, 0.95, 40.0, 10.0)
    regression = Prediction(np.zeros((1, 3)), np.array([[1.0, 0.0, 0.0, 0.0]]), np.array([[0.2, 0.05]]))
    refined = database.refine(regression, np.array([[0.9, 0.1]]), np.zeros(1), Fusion(1, 0.5, 0.5))
    # the neighbour is frame 0, 5 m and 30 deg from the regression, and the query looks like it up to
    # its similarity
    unlike = 1.0 - database.neighbours(np.array([[0.9, 0.1]]), 1)[1][0, 0]
    assert 0.001 < unlike < 0.5
    expected = [1.5 * np.sqrt(0.2 ** 2 + (0.5 * 5.0) ** 2 + (40.0 * unlike) ** 2),
                3.0 * np.sqrt(0.05 ** 2 + (2.0 * np.radians(30.0)) ** 2 + (10.0 * unlike) ** 2)]
    assert np.allclose(refined.sigma[0], expected)
    assert np.allclose(disagreement(regression, positions[:1], quats[:1])[0], [5.0, np.radians(30.0)])
    database.widening = None  # a file without a widening keeps the regression's sigma
    assert np.allclose(database.refine(regression, np.array([[0.9, 0.1]]), np.zeros(1)).sigma, [[0.2, 0.05]])


def test_the_widening_survives_the_file_and_a_broken_one_is_refused():
    database = RetrievalDatabase.build(np.eye(3), np.zeros(3), np.zeros((3, 3)), np.tile([1.0, 0, 0, 0], (3, 1)))
    database.widening = SigmaWidening(0.25, 4.0, 1.2, 0.9, 37, 0.95, 2.0, 0.5)
    assert RetrievalDatabase.from_text(database.to_text()).widening == database.widening
    fit = CovarianceFit((1.5, 0.7), {"position": (2.4, 2.8, 3.5), "orientation": (2.3, 2.6, 3.1),
                                     "pose": (3.1, 3.5, 4.3)}, 37)
    database.widening = replace(database.widening, covariance=fit)
    assert RetrievalDatabase.from_text(database.to_text()).widening.covariance == fit
    with np.load(io.BytesIO(base64.b64decode(database.to_text()))) as stored:  # older nodes refuse it by number
        assert int(stored["format"]) == COVARIANCE_FORMAT > SQUARE_FORMAT
    planar = replace(fit, thresholds={**fit.thresholds, "planar": (2.5, 2.9, 3.6)})
    database.widening = replace(database.widening, covariance=planar)
    assert RetrievalDatabase.from_text(database.to_text()).widening.covariance == planar
    with np.load(io.BytesIO(base64.b64decode(database.to_text()))) as stored:  # nodes before the planar fit
        assert int(stored["format"]) == PLANAR_FORMAT > FLOOR_FORMAT
    bins = (SigmaBins((0.1, 0.3), (1.4, 0.9, 0.6)), SigmaBins((0.02, 0.05), (0.3, 0.2, 0.25)))
    database.widening = replace(database.widening, bins=bins)
    read = RetrievalDatabase.from_text(database.to_text()).widening
    assert read.bins == bins and read == database.widening
    with np.load(io.BytesIO(base64.b64decode(database.to_text()))) as stored:  # nodes before the bins
        assert int(stored["format"]) == BINNED_FORMAT > PLANAR_FORMAT
    assert database.widening.to_dict()["bins"][0] == {"edges": (0.1, 0.3), "factors": (1.4, 0.9, 0.6)}
    for broken in ([0.3, 0.1, 1.0, 1.0, 1.0], [0.1, 1.0, 0.0], [0.1, 0.2, 1.0, 1.0]):
        with pytest.raises(ValueError, match="ascending edges and finite positive factors"):
            SigmaBins.from_array(broken)
    database.widening = replace(database.widening, covariance=fit)
    assert database.widening.to_dict()["covariance"]["variance_ratio"] == [1.5, 0.7]
    # eight numbers: written before the covariance fits, which it then lacks
    assert SigmaWidening.from_array(database.widening.to_array()[:8]).covariance is None
    # six numbers: written before the dissimilarity term, which then weighs nothing
    assert SigmaWidening.from_array(np.array([0.25, 4.0, 1.2, 0.9, 37, 0.95])) == SigmaWidening(0.25, 4.0, 1.2,
                                                                                                0.9, 37)
    for broken in ([-1.0, 1.0, 1.0, 1.0, 37, 0.95], [1.0, 1.0, 0.0, 1.0, 37, 0.95], [np.nan, 1.0, 1.0, 1.0, 37, 0.95]):
        with pytest.raises(ValueError, match="not finite and positive"):
            SigmaWidening.from_array(np.array(broken))


def test_a_factor_per_sigma_bin_covers_each_bin_where_one_factor_covers_only_the_whole():
    """Errors that grow less than the scale does (twice the scale's unit in the lower half, half of it in the
    upper): one factor puts 95% of all frames inside the 95% ball but under-covers the most confident half and
    over-covers the rest; a factor per half covers each at 95%, and the widened sigma carries them."""
    from eposenet_core.runtime.disagreement import calibrated_widening

    rng = np.random.default_rng(5)
    frames = 4000
    sigma = np.stack([rng.uniform(0.1, 1.0, frames), rng.uniform(0.03, 0.08, frames)], axis=1)
    spread = np.zeros((frames, 2))
    scale = np.where(sigma[:, 0] < 0.55, 2.0, 0.5) * sigma[:, 0]
    errors = np.stack([gaussian_errors(scale, rng), gaussian_errors(sigma[:, 1], rng)], axis=1)
    fresh = np.stack([gaussian_errors(scale, rng), gaussian_errors(sigma[:, 1], rng)], axis=1)
    radius = chi3_radius(0.95)
    one = calibrated_widening(SigmaWidening(0.0, 0.0, 1.0, 1.0, 0), sigma, spread, errors)
    binned = calibrated_widening(SigmaWidening(0.0, 0.0, 1.0, 1.0, 0), sigma, spread, errors, bins=2)
    assert one.bins is None and binned.position_factor == pytest.approx(one.position_factor)
    assert binned.bins[0].edges[0] == pytest.approx(0.55, abs=0.03)
    confident = sigma[:, 0] < binned.bins[0].edges[0]
    assert binned.bins[0].factors == pytest.approx((2.0, 0.5), rel=0.08)
    assert binned.bins[1].factors == pytest.approx((1.0, 1.0), rel=0.1)  # orientation: no pattern to find
    for widening, low, high in ((one, 0.90, 1.0), (binned, 0.95, 0.95)):
        widened = widening.widened(sigma, spread)
        covered = fresh[:, 0] <= radius * widened[:, 0]
        assert np.mean(covered) == pytest.approx(0.95, abs=0.015)
        assert np.mean(covered[confident]) == pytest.approx(low, abs=0.02)
        assert np.mean(covered[~confident]) == pytest.approx(high, abs=0.02)
    # the covariance fit is of the binned sigma: Gaussian errors in each bin, so variance-matched again
    assert binned.covariance.variance_ratio[0] == pytest.approx(1.0, abs=0.06)
    assert abs(one.covariance.variance_ratio[0] - 1.0) > 0.15


def test_sigma_bins_need_enough_frames_in_each():
    rng = np.random.default_rng(6)
    scales = rng.uniform(0.1, 1.0, 60)
    errors = gaussian_errors(scales, rng)
    assert len(SigmaBins.fit(errors, scales, 3).factors) == 3  # 20 frames a bin: split conformal needs 19
    with pytest.raises(ValueError, match="leave 15 in the smallest of 4 sigma bins.*needs 19 in each"):
        SigmaBins.fit(errors, scales, 4)
    with pytest.raises(ValueError, match="1 or more"):
        SigmaBins.fit(errors, scales, 0)
