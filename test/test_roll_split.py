"""The benchmarks' reading of the roll from the equivariant head's phase alone: a phase that turns
against the camera's roll reads it exactly, across the +/-180 deg wrap, and one that does not is caught."""
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent.parent / "bench"))

from roll_split import phase_reading  # noqa: E402

RNG = np.random.default_rng(0)
TRAIN_ROLL, TEST_ROLL = RNG.uniform(-10, 10, 200), RNG.uniform(-10, 10, 100)
OFFSET = 175.0  # so the phase crosses +/-180 deg


def test_a_phase_that_turns_against_the_roll_reads_it_exactly():
    error, spread = phase_reading(TRAIN_ROLL, OFFSET - TRAIN_ROLL, TEST_ROLL, OFFSET - TEST_ROLL)
    assert error < 1e-9
    assert np.isclose(spread, TEST_ROLL.std(), atol=0.05)


def test_a_phase_that_turns_the_wrong_way_or_not_at_all_is_caught():
    wrong_way, _ = phase_reading(TRAIN_ROLL, OFFSET + TRAIN_ROLL, TEST_ROLL, OFFSET + TEST_ROLL)
    assert wrong_way > 4.0  # twice the roll: a median near 10 deg
    noise = RNG.uniform(-30, 30, TEST_ROLL.size)
    unrelated, spread = phase_reading(TRAIN_ROLL, OFFSET - TRAIN_ROLL, TEST_ROLL, OFFSET - TEST_ROLL + noise)
    assert unrelated > 5.0 and spread > 2 * TEST_ROLL.std()
