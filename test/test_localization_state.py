"""The localized state's hysteresis and timeout, frame by frame."""
import pytest

from eposenet_ros.localization_state import LocalizationState


def run(state, verdicts, start_s=0.0):
    """Feed verdicts one per 0.1 s; the state after each."""
    return [(state.update(v, start_s + 0.1 * k), state.localized)[1] for k, v in enumerate(verdicts)]


def test_it_turns_localized_at_the_threshold_and_holds_through_fewer_failures():
    state = LocalizationState(window=10, threshold=7)
    after = run(state, [True] * 7)
    assert after == [False] * 6 + [True]  # the 7th passing frame switches it, not an earlier one
    assert run(state, [False] * 3) == [True] * 3  # 7 of the last 10 still passed: three bad frames do not lose it
    assert run(state, [False] * 4) == [True] * 3 + [False]  # the 7th failure in the window does


def test_one_frame_either_way_never_flips_it_where_a_majority_rule_would():
    verdicts = [True] * 10 + [False, True] * 5  # half the frames pass: a majority rule flips on every frame
    state = LocalizationState(window=10, threshold=7)
    assert run(state, verdicts)[10:] == [True] * 10
    flicker = LocalizationState(window=1, threshold=1)  # no band to hold in: the same frames flip it every frame
    assert run(flicker, verdicts)[10:] == [False, True] * 5


def test_a_gap_in_the_frames_loses_it_and_the_frames_before_do_not_count_after():
    state = LocalizationState(window=3, threshold=2, timeout_s=1.0)
    run(state, [True, True])
    assert state.localized and not state.check_timeout(1.05)  # 0.95 s since the last frame
    assert state.check_timeout(1.2) and not state.localized
    assert run(state, [True], start_s=2.0) == [False]  # one passing frame after the gap is not two
    assert not LocalizationState(3, 2, timeout_s=0.0).check_timeout(1e9)  # 0: no timeout
    lost = LocalizationState(window=3, threshold=2, timeout_s=1.0)
    run(lost, [True])  # one short of localized ...
    assert run(lost, [True], start_s=5.0) == [False]  # ... and the frame before the gap does not count


@pytest.mark.parametrize("window, threshold", [(10, 5), (10, 11), (4, 0)])
def test_a_threshold_both_sides_could_reach_is_refused(window, threshold):
    with pytest.raises(ValueError, match="threshold"):
        LocalizationState(window, threshold)
