"""Per-frame uncertainty: calibration maths, the per-frame loss, training, export and evaluation."""
import csv

import numpy as np
import pytest
import torch
from cli_harness import run_command

from eposenet_core.commands.train import load_splits, run_options
from eposenet_core.evaluation.inference import predict_dataset
from eposenet_core.evaluation.metrics import PoseErrors
from eposenet_core.runtime import uncertainty
from eposenet_core.runtime.checkpoint import load_checkpoint
from eposenet_core.runtime.model_files import TorchPoseModel, model_from_checkpoint
from eposenet_core.training.loss import LearnedWeightsLoss


def gaussian_norms(rng, sigma):
    """Norms of 3-D isotropic Gaussian vectors with per-frame std ``sigma``."""
    return np.linalg.norm(rng.normal(size=(len(sigma), 3)) * np.asarray(sigma)[:, None], axis=1)


def test_calibration_recovers_the_factor_and_gives_nominal_coverage():
    rng = np.random.default_rng(0)
    true_sigma = rng.uniform(0.05, 2.0, 20000)
    errors = gaussian_norms(rng, true_sigma)
    scales = true_sigma / 0.37  # the network's scale is off by an unknown constant
    factor = uncertainty.fit_factor(errors, scales)
    assert abs(factor - 0.37) < 0.01
    sigma = factor * scales
    for k, nominal in uncertainty.CHI3_COVERAGE.items():
        assert abs(uncertainty.coverage(errors, sigma, k) - nominal) < 0.01
    # per-frame sigmas beat the best constant one on data whose spread varies
    constant = np.full_like(errors, uncertainty.fit_factor(errors, np.ones_like(errors)))
    assert uncertainty.gaussian_nll(errors, sigma) < uncertainty.gaussian_nll(errors, constant) - 0.3
    # and a wrong factor is visibly miscalibrated: the check has teeth
    assert uncertainty.coverage(errors, 0.5 * sigma, 1) < uncertainty.CHI3_COVERAGE[1] - 0.1


def test_the_chi_quantiles_are_the_known_ones():
    """The facts a Mahalanobis gate is set from: 0.199 / 0.739 / 0.971 inside 1 / 2 / 3 sigma; 68.3% inside
    1.88 sigma and 95% inside 2.80 (the square roots of chi-square(3)'s 3.53 and 7.81)."""
    assert [round(uncertainty.CHI3_COVERAGE[k], 3) for k in (1, 2, 3)] == [0.199, 0.739, 0.971]
    assert uncertainty.chi3_radius(0.6827) == pytest.approx(1.878, abs=1e-3)
    assert uncertainty.chi3_radius(0.95) == pytest.approx(np.sqrt(7.8147), abs=1e-4)
    assert uncertainty.frames_needed(0.95) == 19 and uncertainty.frames_needed(0.9) == 9


def test_the_calibration_warns_until_the_corrected_rank_is_below_the_largest_error():
    assert "no coverage guarantee" in uncertainty.calibration_warning(18)
    assert "only through their largest error" in uncertainty.calibration_warning(37)  # ceil(38 * 0.95) = 37
    assert "only through their largest error" in uncertainty.calibration_warning(38)  # ceil(39 * 0.95) = 38
    assert "loosely: its 95% ball holds 88-99% of new frames" in uncertainty.calibration_warning(39)  # 38 < 39
    assert "200 frames: 92-97%" in uncertainty.calibration_warning(199)
    assert uncertainty.calibration_warning(uncertainty.CALIBRATION_FRAMES) is None


def test_the_coverage_range_is_that_of_the_conformal_rank_over_many_calibrations():
    """A new frame's score is below the calibration's k-th smallest of n with probability the k-th order statistic
    of n uniforms; 20000 simulated calibrations of 39 frames put its 5-95% range where coverage_range says, and
    one rank lower would not."""
    draws = np.sort(np.random.default_rng(3).uniform(size=(20000, 39)), axis=1)
    simulated = np.quantile(draws[:, 37], [0.05, 0.95])  # ceil(40 * 0.95) = 38th smallest
    assert uncertainty.coverage_range(39) == pytest.approx(tuple(simulated), abs=0.004)
    one_lower = np.quantile(draws[:, 36], [0.05, 0.95])
    assert uncertainty.coverage_range(39)[0] - one_lower[0] > 0.01


def test_the_conformal_factor_takes_the_corrected_rank():
    """39 frames at level 0.95: the ceil(40 * 0.95) = 38th smallest score, over the 95% radius; 10 frames are too
    few for that rank and take the largest."""
    scores = np.arange(1.0, 40.0)
    assert uncertainty.conformal_factor(scores, np.ones(39)) == pytest.approx(38.0 / uncertainty.chi3_radius(0.95))
    assert uncertainty.conformal_factor(scores[:10], np.ones(10)) == pytest.approx(10.0 / uncertainty.chi3_radius(0.95))


def heavy_tailed_norms(rng, sigma, dof: float = 3.0):
    """Norms of 3-D Student-t vectors (``dof`` degrees of freedom) with per-frame scale ``sigma``."""
    z = rng.normal(size=(len(sigma), 3)) / np.sqrt(rng.chisquare(dof, len(sigma)) / dof)[:, None]
    return np.linalg.norm(z * np.asarray(sigma)[:, None], axis=1)


def test_conformal_calibration_covers_its_level_on_heavy_tails_where_maximum_likelihood_does_not():
    """Fitted on 2000 heavy-tailed (Student-t, 3 dof) validation frames, tested on 20000 new ones: the conformal
    factor puts 95% +/- 1 point inside the 95% ball; the maximum-likelihood factor (93.5% here) and a factor 15%
    too small miss it."""
    rng = np.random.default_rng(1)
    sigma_val, sigma_new = rng.uniform(0.05, 2.0, 2000), rng.uniform(0.05, 2.0, 20000)
    val, new = heavy_tailed_norms(rng, sigma_val), heavy_tailed_norms(rng, sigma_new)
    radius = uncertainty.chi3_radius(0.95)
    conformal = uncertainty.fit_calibration(val, val, np.stack([sigma_val, sigma_val], 1))
    assert conformal["method"] == "conformal" and conformal["level"] == 0.95 and conformal["frames"] == 2000
    assert abs(uncertainty.coverage(new, conformal["position"] * sigma_new, radius) - 0.95) < 0.01
    ml = uncertainty.fit_calibration(val, val, np.stack([sigma_val, sigma_val], 1), method="ml")["position"]
    assert uncertainty.coverage(new, ml * sigma_new, radius) < 0.94
    assert uncertainty.coverage(new, 0.85 * conformal["position"] * sigma_new, radius) < 0.93
    # on Gaussian errors both recover the true factor
    gaussian = gaussian_norms(rng, sigma_new)
    assert uncertainty.conformal_factor(gaussian, sigma_new / 0.37) == pytest.approx(0.37, rel=0.02)
    with pytest.raises(ValueError, match="unknown calibration 'median'"):
        uncertainty.fit_calibration(val, val, np.stack([sigma_val, sigma_val], 1), method="median")


def test_auroc_orders_and_handles_ties():
    assert uncertainty.auroc([0.1, 0.2], [0.3, 0.4]) == 1.0
    assert uncertainty.auroc([0.3, 0.4], [0.1, 0.2]) == 0.0
    assert uncertainty.auroc([1.0, 1.0], [1.0, 1.0]) == 0.5


def test_calibrated_sigma_and_covariance():
    sigma = uncertainty.calibrated_sigma(np.log([[0.5, 0.1]]), {"position": 2.0, "orientation": 3.0})
    assert np.allclose(sigma, [[1.0, 0.3]])
    assert uncertainty.calibrated_sigma(None, {"position": 1.0, "orientation": 1.0}) is None
    assert np.allclose(np.diag(uncertainty.covariance_6x6(sigma[0])), [1.0] * 3 + [0.09] * 3)


def test_a_calibration_is_checked_before_any_sigma_goes_out():
    assert uncertainty.checked_calibration({"uncertainty": False}) is None
    assert uncertainty.checked_calibration({"uncertainty": True, "uncertainty_calibration": {
        "position": 0.7, "orientation": 1.3}}) == {"position": 0.7, "orientation": 1.3}
    broken_ones = (None, {"position": 0.7}, {"position": -1.0, "orientation": 1.3},
                   {"position": float("inf"), "orientation": 1.0})
    for broken in broken_ones:
        with pytest.raises(ValueError, match="calibration"):
            uncertainty.checked_calibration({"uncertainty": True, "uncertainty_calibration": broken})


def test_per_frame_loss_weights_each_frame_by_its_own_scale():
    loss = LearnedWeightsLoss(per_frame=True)
    assert not list(loss.parameters())  # nothing left without a gradient under DDP
    t_gt, q_gt = torch.zeros(2, 3), torch.tensor([[1.0, 0, 0, 0]] * 2)
    t = torch.tensor([[1.0, 0, 0], [4.0, 0, 0]])
    log_scale = torch.log(torch.tensor([[1.0, 0.5], [4.0, 0.5]])).requires_grad_(True)
    total, _, _ = loss(t, q_gt.clone(), t_gt, q_gt, log_scale)
    total.backward()
    # at s = log|error| the position gradient vanishes: each frame's scale is its own error
    assert torch.allclose(log_scale.grad[:, 0], torch.zeros(2), atol=1e-6)
    with pytest.raises(ValueError, match="per frame"):
        loss(t, q_gt, t_gt, q_gt)
    with pytest.raises(ValueError, match="per frame"):
        LearnedWeightsLoss()(t, q_gt, t_gt, q_gt, log_scale)


def test_training_with_uncertainty_calibrates_exports_and_evaluates(tmp_path):
    run, onnx_file, report = tmp_path / "run", tmp_path / "model.onnx", tmp_path / "eval"
    data = ["--scene-seed", "3", "--synthetic-size", "40", "24", "--train-frames", "40", "--test-frames", "8"]
    result = run_command("train", [*data, "--image-size", "36", "--crop-size", "33", "--width", "0.125", "--mlp-dims",
                                   "16", "16", "--batch-size", "8", "--lr", "1e-3", "--quiet", "--num-threads", "1",
                                   "--workers", "0", "--epochs", "2", "--uncertainty", "--calibration-frames", "8",
                                   "--out", run])
    assert result.returncode == 0, result.stderr
    payload = load_checkpoint(run / "last.ckpt")
    calibration = payload["uncertainty_calibration"]
    assert calibration["position"] > 0 and calibration["orientation"] > 0
    splits = load_splits(run_options(payload))
    assert (calibration["method"], calibration["level"], calibration["frames"]) == ("conformal", 0.95, 7)
    assert len(splits.calibration) == 7  # 8 asked, rounded per recording
    assert "7 calibration frames are too few to calibrate sigma at 95%" in result.stderr  # 19 needed
    assert payload["log"][-1]["val_position_sigma_factor"] == calibration["position"]
    # the factors recomputed from the calibration frames' errors and raw scales (the validation frames' would
    # give others): orientation in radians (in degrees its factor would be 57.3 times larger), and the
    # covariance fit of the sigma they give
    model, preprocessing = model_from_checkpoint(payload)
    val = splits.calibration
    raw = predict_dataset(TorchPoseModel(model.export(), preprocessing, {}), val)
    errors = PoseErrors.between(raw.position, raw.quaternion, val.positions, val.quaternions)
    radians = np.radians(errors.orientation_deg)
    on_val = predict_dataset(TorchPoseModel(model.export(), preprocessing, {}), splits.val)
    val_errors = PoseErrors.between(on_val.position, on_val.quaternion, splits.val.positions, splits.val.quaternions)
    assert calibration["position"] != pytest.approx(uncertainty.conformal_factor(val_errors.position_m,
                                                                                 on_val.sigma[:, 0]), rel=1e-4)
    assert calibration["orientation"] == pytest.approx(uncertainty.conformal_factor(radians, raw.sigma[:, 1]), rel=1e-4)
    assert calibration["position"] == pytest.approx(uncertainty.conformal_factor(errors.position_m, raw.sigma[:, 0]),
                                                    rel=1e-4)
    sigma = raw.sigma * [calibration["position"], calibration["orientation"]]
    expected = uncertainty.fit_covariance(np.stack([errors.position_m, radians], axis=1), sigma)
    assert uncertainty.CovarianceFit.from_dict(calibration["covariance"]).variance_ratio == pytest.approx(
        expected.variance_ratio, rel=1e-4)
    export = run_command("export", [run / "last.ckpt", "-o", onnx_file])
    assert export.returncode == 0, export.stderr
    assert "per-frame uncertainty" in export.stdout
    evaluate = run_command("evaluate", [onnx_file, *data, "--out", report])
    assert evaluate.returncode == 0, evaluate.stderr
    with open(report / "errors.csv") as stream:
        rows = list(csv.DictReader(stream))
    assert len(rows) == 8 and all(float(r["position_sigma_m"]) > 0 for r in rows)
    assert len({r["position_sigma_m"] for r in rows}) > 1  # per frame, not one constant


def known_scale_errors(n: int) -> np.ndarray:
    """Error norms [n, 2] of position N(0, 0.3^2 I_3) [m] and orientation N(0, 0.05^2 I_3) [rad]."""
    rng = np.random.default_rng(5)
    return np.stack([gaussian_norms(rng, np.full(n, 0.3)), gaussian_norms(rng, np.full(n, 0.05))], axis=1)


def test_a_gaussian_sample_of_known_scale_gives_that_scale_as_variance_and_its_chi_square_quantiles():
    """Position errors N(0, 0.3^2 I), orientation N(0, 0.05^2 I), every raw scale 1: the variance-matched
    factor is the scale, the quantile (conformal) factor puts the chi distribution's 95% quantile of it at
    the 95% ball, and each threshold is the chi distribution's quantile (3-D: 2.500 / 2.795 / 3.368; 6-D:
    3.263 / 3.548 / 4.100)."""
    errors = known_scale_errors(20000)
    fit = uncertainty.fit_covariance(errors, np.ones_like(errors))
    assert fit.variance_ratio == pytest.approx((0.3, 0.05), rel=0.02)
    chi3, chi6 = (2.500, 2.795, 3.368), (3.263, 3.548, 4.100)
    for name, expected in (("position", chi3), ("orientation", chi3), ("pose", chi6)):
        assert fit.thresholds[name] == pytest.approx(expected, rel=0.02)
    calibrated = uncertainty.fit_calibration(errors[:, 0], errors[:, 1], np.ones_like(errors))
    assert calibrated["position"] * uncertainty.chi3_radius(0.95) == pytest.approx(0.3 * 2.795, rel=0.02)
    # a Gaussian's quantile and variance sigmas agree, so the ratio the calibration stores is about 1
    assert calibrated["covariance"]["variance_ratio"] == pytest.approx([1.0, 1.0], rel=0.03)


def heavy_tailed_errors(n: int, seed: int) -> np.ndarray:
    """Error vectors [n, 6] (position m, orientation rad): 90% of frames good, 10% lost in both, as a
    localizer's are."""
    rng = np.random.default_rng(seed)
    lost = rng.random(n) < 0.1
    scale = np.where(lost[:, None], [1.0, 0.2], [0.1, 0.02])
    return rng.normal(0.0, 1.0, (n, 6)) * np.repeat(scale, 3, axis=1)


def ekf_rejections(vectors: np.ndarray, sigma: np.ndarray, threshold: float) -> float:
    """Share of fixes robot_localization rejects: those whose squared Mahalanobis distance under the
    measurement covariance (the filter's own taken as 0) exceeds threshold^2 (filter_base.cpp,
    checkMahalanobisThreshold)."""
    squared = np.sum(vectors ** 2 / np.repeat(sigma, 3) ** 2, axis=1)
    return float(np.mean(squared >= threshold ** 2))


def test_a_simulated_ekf_gate_rejects_the_stated_share_where_a_chi_square_threshold_would_not():
    calibration = heavy_tailed_errors(20000, seed=2)
    norms = np.stack([np.linalg.norm(calibration[:, :3], axis=1), np.linalg.norm(calibration[:, 3:], axis=1)], 1)
    fit = uncertainty.fit_covariance(norms, np.ones_like(norms))
    new = heavy_tailed_errors(40000, seed=3)
    published = fit.variance_sigma(np.ones(2))
    squared_over_d = np.mean(np.sum(new ** 2 / np.repeat(published, 3) ** 2, axis=1)) / 6
    assert squared_over_d == pytest.approx(1.0, abs=0.08)  # variance-matched on new frames
    for level in uncertainty.REJECTION_LEVELS:
        assert ekf_rejections(new, published, fit.threshold("pose", level)) == pytest.approx(1 - level, abs=0.01)
    # the Gaussian's own threshold on the same covariance rejects well off the stated 5% on such errors
    assert abs(ekf_rejections(new, published, 3.548) - 0.05) > 0.02
    # and the quantile covariance is wider than the variance-matched one: an EKF would under-weight the fix
    quantile = uncertainty.fit_calibration(norms[:, 0], norms[:, 1], np.ones_like(norms))
    assert quantile["position"] > 1.3 * published[0] and quantile["orientation"] > 1.3 * published[1]


def norms_and_planar(vectors: np.ndarray):
    """(norms [n, 2], planar errors [n, 2]) of error vectors [n, 6] (position m, orientation rad, world
    frame): what fit_covariance takes."""
    norms = np.stack([np.linalg.norm(vectors[:, :3], axis=1), np.linalg.norm(vectors[:, 3:], axis=1)], 1)
    return norms, np.stack([np.linalg.norm(vectors[:, :2], axis=1), np.abs(vectors[:, 5])], 1)


def planar_ekf_rejections(vectors: np.ndarray, sigma: np.ndarray, threshold: float) -> float:
    """The share a ``two_d_mode`` filter rejects: robot_localization's test over x, y and yaw alone."""
    planar_sigma = np.array([sigma[0], sigma[0], sigma[1]])
    return float(np.mean(np.sum(vectors[:, [0, 1, 5]] ** 2 / planar_sigma ** 2, axis=1) >= threshold ** 2))


def test_the_planar_thresholds_are_chi_quantiles_for_a_gaussian_and_a_planar_gate_rejects_their_share():
    """Gaussian errors: x, y and yaw are three Gaussian axes, so the planar thresholds are chi_3's
    (2.500 / 2.795 / 3.368). On heavy-tailed errors a simulated two_d_mode gate at the stated threshold
    rejects the stated share; chi_3's 95% threshold does not."""
    rng = np.random.default_rng(7)
    gaussian = rng.normal(size=(20000, 6)) * np.repeat([0.3, 0.05], 3)
    norms, planar = norms_and_planar(gaussian)
    fit = uncertainty.fit_covariance(norms, np.ones_like(norms), planar)
    assert fit.thresholds["planar"] == pytest.approx((2.500, 2.795, 3.368), rel=0.02)
    norms, planar = norms_and_planar(heavy_tailed_errors(20000, seed=2))
    fit = uncertainty.fit_covariance(norms, np.ones_like(norms), planar)
    new = heavy_tailed_errors(40000, seed=3)
    published = fit.variance_sigma(np.ones(2))
    for level in uncertainty.REJECTION_LEVELS:
        assert planar_ekf_rejections(new, published, fit.threshold("planar", level)) == pytest.approx(
            1 - level, abs=0.01)
    assert abs(planar_ekf_rejections(new, published, 2.795) - 0.05) > 0.02
    # without the planar errors the fit states none, and a file's fit from before them still loads
    before = uncertainty.fit_covariance(norms, np.ones_like(norms))
    assert before.threshold("planar", 0.95) is None and before.dimensions == ("position", "orientation", "pose")
    assert uncertainty.CovarianceFit.from_array(before.to_array()) == before
    assert uncertainty.CovarianceFit.from_dict(before.to_dict()) == before
    assert uncertainty.CovarianceFit.from_array(fit.to_array()) == fit


def test_a_covariance_fit_survives_its_file_forms_and_a_malformed_one_is_refused():
    errors = known_scale_errors(200)
    fit = uncertainty.fit_covariance(errors, np.ones_like(errors))
    assert uncertainty.CovarianceFit.from_array(fit.to_array()) == fit
    assert uncertainty.CovarianceFit.from_dict(fit.to_dict()) == fit
    broken = fit.to_dict()
    broken["thresholds"]["pose"] = [1.0, float("nan"), 2.0]
    with pytest.raises(ValueError, match="covariance fit"):
        uncertainty.CovarianceFit.from_dict(broken)
    with pytest.raises(ValueError, match="covariance fit"):
        uncertainty.CovarianceFit.from_dict({**fit.to_dict(), "levels": [0.5, 0.95, 0.99]})
    with pytest.raises(ValueError, match="covariance fit"):
        uncertainty.CovarianceFit.from_array(fit.to_array()[:-1])
    shifted = fit.to_dict()  # nine thresholds, but not three per dimension
    shifted["thresholds"]["position"], shifted["thresholds"]["pose"] = [2.0, 2.5], [3.0, 3.5, 4.0, 4.5]
    with pytest.raises(ValueError, match="covariance fit"):
        uncertainty.CovarianceFit.from_dict(shifted)
