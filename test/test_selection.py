"""How a run picks best.ckpt and its validation frames (a score of both errors, whole held-out sequences),
and which checkpoint a run folder means."""
import math

import numpy as np
import pytest

from eposenet_core.data.datasets.base import PoseDataset, held_out_split
from eposenet_core.training.run_log import RunLog
from eposenet_core.training.selection import Reference, selection_score, untrained_warning


class Poses(PoseDataset):
    def __init__(self, sequence_ids):
        self.sequence_ids = np.asarray(sequence_ids)
        n = len(self.sequence_ids)
        self.positions = np.arange(3 * n, dtype=float).reshape(n, 3)
        self.quaternions = np.tile([1.0, 0.0, 0.0, 0.0], (n, 1))


REFERENCE = Reference(position_m=2.0, orientation_deg=90.0)


def test_the_score_weighs_both_errors_by_the_mean_pose_baseline():
    assert selection_score(1.0, 45.0, REFERENCE) == pytest.approx(1.0)
    # the case issue 19 met: a better position but no orientation loses to a model that learned both
    no_orientation = selection_score(0.6, 100.0, REFERENCE)
    both = selection_score(0.7, 20.0, REFERENCE)
    assert both < no_orientation


def test_best_is_judged_on_the_score_and_old_rows_start_afresh(tmp_path):
    log = RunLog(tmp_path)
    assert log.add({"epoch": 1, "val_score": 1.5})
    assert not log.add({"epoch": 2, "val_score": 1.6})
    assert log.add({"epoch": 3, "val_score": 1.2}) and log.best_index == 2
    # rows of a run from before the score: its position-only best cannot block the new criterion
    old = RunLog(tmp_path, [{"epoch": 1, "val_median_position_m": 0.1}], best=0.1)
    assert old.best == math.inf and old.best_index == -1
    assert old.add({"epoch": 2, "val_score": 1.9})


def test_untrained_warning_names_what_was_not_learned():
    warning = untrained_warning(0.5, 85.0, REFERENCE)
    assert warning is not None and "orientation (85.0 deg against 90.0 deg)" in warning and "position" not in warning
    assert "position (1.800 m" in untrained_warning(1.8, 10.0, REFERENCE)
    assert untrained_warning(0.5, 20.0, REFERENCE) is None


def test_sequence_split_holds_out_the_last_whole_sequences():
    data = Poses([0] * 10 + [1] * 10 + [2] * 10 + [3] * 10)
    train, val = held_out_split(data, 0.1)  # auto: four sequences, so whole ones
    assert set(val.sequence_ids.tolist()) == {3} and len(val) == 10
    assert set(train.sequence_ids.tolist()) == {0, 1, 2}
    train, val = held_out_split(data, 0.4, "sequence")  # enough sequences to reach the fraction
    assert set(val.sequence_ids.tolist()) == {2, 3}


def test_tail_split_holds_out_the_end_of_each_sequence():
    data = Poses([0] * 10 + [1] * 10)
    train, val = held_out_split(data, 0.2)  # auto: two sequences are too few to give one away
    assert val.indices.tolist() == [8, 9, 18, 19]
    train, val = held_out_split(Poses([0] * 10 + [1] * 10 + [2] * 10), 0.2, "tail")
    assert len(val) == 6 and set(val.sequence_ids.tolist()) == {0, 1, 2}


def test_segments_split_spreads_runs_and_keeps_their_neighbours_out_of_training():
    from eposenet_core.data.datasets.base import SEGMENTS_PER_SEQUENCE

    data = Poses([0] * 300)
    train, val = held_out_split(data, 0.1, "segments")
    held = val.indices
    assert len(held) == 30 and not set(held) & set(train.indices.tolist())
    assert len(train) == 300 - 3 * 30  # each run's neighbours, as many as the run has, leave training
    sixths = np.bincount(held * SEGMENTS_PER_SEQUENCE // 300, minlength=SEGMENTS_PER_SEQUENCE)
    assert sixths.tolist() == [5] * SEGMENTS_PER_SEQUENCE  # one run in every sixth of the route
    gap = np.abs(train.indices[:, None] - held[None]).min()
    assert gap > 5  # no training frame within a run's length of a validation frame
    _, tail = held_out_split(data, 0.1, "tail")  # the same checks fail on the tail split: one place
    assert np.bincount(tail.indices * SEGMENTS_PER_SEQUENCE // 300, minlength=6).tolist() != [5] * 6
    with pytest.raises(ValueError, match="too few frames"):
        held_out_split(Poses([0] * 4), 0.1, "segments")


def root_indices(dataset) -> set:
    """The frames of the underlying dataset that a chain of subsets holds."""
    indices = np.arange(len(dataset))
    while hasattr(dataset, "base"):
        indices, dataset = dataset.indices[indices], dataset.base
    return set(indices.tolist())


def disjoint(*splits) -> bool:
    sets = [root_indices(s) for s in splits]
    return all(not a & b for i, a in enumerate(sets) for b in sets[i + 1:])


@pytest.mark.parametrize("mode", ["tail", "segments", "sequence"])
def test_the_calibration_split_is_disjoint_from_training_and_validation(mode):
    from eposenet_core.data.datasets.base import SubsetDataset, calibration_split

    data = Poses(sum(([k] * 300 for k in range(4)), []))
    train, val = held_out_split(data, 0.1, mode)
    before = len(train)
    train, calibration = calibration_split(train, 100)
    assert disjoint(train, val, calibration) and 96 <= len(calibration) <= 104
    assert len(train) == before - len(calibration)  # the tail of each recording: no guard frames lost
    assert set(calibration.sequence_ids.tolist()) == set(train.sequence_ids.tolist())
    shared = SubsetDataset(calibration.base, np.append(calibration.indices, train.indices[0]))
    assert not disjoint(train, val, shared)  # the check sees one shared frame
    with pytest.raises(ValueError, match="at most half"):
        calibration_split(train, len(train) // 2 + 1)


def test_the_default_calibration_split_takes_200_frames_where_the_data_allows():
    from eposenet_core.commands.train import load_splits, parse_run_args
    from eposenet_core.data.datasets.base import default_calibration_frames

    assert [default_calibration_frames(n) for n in (150, 300, 1000, 4000)] == [0, 30, 100, 200]
    assert default_calibration_frames(60, "validation") == 30
    options = ["--out", "unused", "--synthetic-size", "24", "18", "--train-frames", "300"]
    splits = load_splits(parse_run_args(options))
    # 26 of the 263 training frames, rounded per recording
    assert 26 <= len(splits.calibration) <= 28 and disjoint(splits.train, splits.val, splits.calibration)
    assert len(splits.train) + len(splits.val) + len(splits.calibration) == 300
    off = load_splits(parse_run_args([*options, "--calibration-frames", "0"]))
    assert off.calibration is None and off.calibrating is off.val and len(off.train) + len(off.val) == 300


def test_sequence_split_needs_two_sequences():
    with pytest.raises(ValueError, match="two or more sequences"):
        held_out_split(Poses([0] * 10), 0.1, "sequence")


def test_warm_up_rises_linearly_then_the_cosine_runs_to_zero():
    from eposenet_core.training.schedule import learning_rate_factor

    factors = [learning_rate_factor(e, 6, "cosine", warmup=2) for e in range(7)]
    assert factors[:2] == pytest.approx([1 / 3, 2 / 3])
    assert factors[2:] == pytest.approx([0.5 * (1 + math.cos(math.pi * k / 4)) for k in range(5)])
    assert [learning_rate_factor(e, 4, "constant") for e in range(4)] == [1.0] * 4
    assert learning_rate_factor(0, 4, "cosine") == 1.0  # no warm-up: the first epoch at the full rate


def test_a_run_folder_means_its_last_checkpoint_and_falls_back_to_its_best(tmp_path):
    """The cosine schedule's end is what a run folder gives eval, export and the node (docs/training.md, "The
    run folder"); a folder holding only best.ckpt still loads. Fails if the folder resolved to best.ckpt."""
    from eposenet_core.runtime.checkpoint import load_checkpoint, save_checkpoint

    save_checkpoint(tmp_path / "best.ckpt", {"epoch": 3})
    assert load_checkpoint(tmp_path)["epoch"] == 3
    save_checkpoint(tmp_path / "last.ckpt", {"epoch": 9})
    assert load_checkpoint(tmp_path)["epoch"] == 9
    assert load_checkpoint(tmp_path / "best.ckpt")["epoch"] == 3
