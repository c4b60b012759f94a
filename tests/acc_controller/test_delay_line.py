"""The delay line returns what was pushed exactly ``delay`` seconds ago."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from acc_controller.delay_line import DelayLine, delay_in_steps
from acc_controller.validation import ParameterError


def _run_linear(
    delay: float, step: float, slope: np.ndarray, n_push: int, midpoint: bool = False
) -> tuple[np.ndarray, float]:
    """Push x(t) = 1 + slope·t at t = 0, h, 2h, ...; return the last read and the last time."""
    line = DelayLine(len(slope), 1, 1, delay, step, target_channel=None, midpoint=midpoint)
    t = 0.0
    for k in range(n_push):
        t = k * step
        line.push((1.0 + slope * t)[:, None], np.zeros((len(slope), 1), dtype=np.int64))
    return line.read()[0][:, 0], t


@settings(max_examples=200, deadline=None)
@given(
    step=st.floats(0.005, 0.5),
    steps_of_delay=st.one_of(st.just(0.0), st.floats(1.0, 40.0)),
    slope=st.floats(-50.0, 50.0),
)
def test_delays_a_linear_signal_by_exactly_theta(step, steps_of_delay, slope):
    # Reference: the closed form x(t - θ) = 1 + slope·(t - θ). Linear interpolation
    # between samples is exact for a linear signal, so the only error is round-off
    # (tolerance 1e-9 relative to the signal's magnitude, ~1e4 ulps of the sums).
    delay = steps_of_delay * step
    n_push = int(np.ceil(steps_of_delay)) + 5
    got, t = _run_linear(delay, step, np.array([slope]), n_push)
    expected = 1.0 + slope * (t - delay)
    assert got[0] == pytest.approx(expected, rel=1e-9, abs=1e-9 * (1 + abs(slope) * t))


@settings(max_examples=200, deadline=None)
@given(
    step=st.floats(0.005, 0.5),
    steps_of_delay=st.floats(1.0, 40.0),
    slope=st.floats(-50.0, 50.0),
)
def test_midpoint_reads_a_linear_signal_half_a_step_later(step, steps_of_delay, slope):
    # Reference: the closed form x(t + h/2 - θ) = 1 + slope·(t + h/2 - θ), exact for a
    # linear signal up to round-off (tolerance as above).
    delay = steps_of_delay * step
    n_push = int(np.ceil(steps_of_delay)) + 5
    got, t = _run_linear(delay, step, np.array([slope]), n_push, midpoint=True)
    expected = 1.0 + slope * (t + step / 2 - delay)
    assert got[0] == pytest.approx(expected, rel=1e-9, abs=1e-9 * (1 + abs(slope) * t))


@pytest.mark.parametrize(("delay", "held_age"), [(0.1, 1), (0.3, 3), (0.32, 4), (0.37, 4)])
def test_midpoint_keeps_held_channels_and_target_switches_on_their_sample(delay, held_age):
    # Reference: the held sample is ceil(θ/h) steps old with or without the midpoint
    # reading, and a reading whose bracketing samples saw another vehicle takes that
    # held sample whole (never a blend of two vehicles).
    plain = DelayLine(1, 1, 1, delay, 0.1, target_channel=0)
    mid = DelayLine(1, 1, 1, delay, 0.1, target_channel=0, midpoint=True)
    for k in range(12):
        target = int(k >= 8)  # the sensed vehicle changes at sample 8
        for line in (plain, mid):
            line.push(np.array([[100.0 * target + k]]), np.array([[target]]))
        cont, held = mid.read()
        assert held[0, 0] == plain.read()[1][0, 0] == int(k - held_age >= 8)
        newer = math.ceil(k + 0.5 - delay / 0.1 - 1e-9)  # newer sample bracketing t + h/2 - θ
        if held[0, 0] == 0 and newer >= 8:
            assert cont[0, 0] == k - held_age
        elif held[0, 0] == 0 and k >= 5:  # the buffer (zeros at first) is full
            assert cont[0, 0] == pytest.approx(k + 0.5 - delay / 0.1, abs=1e-9)


@settings(max_examples=100, deadline=None)
@given(step=st.floats(0.001, 0.5), whole=st.integers(0, 60), seed=st.integers(0, 2**32 - 1))
def test_whole_step_delays_return_the_stored_sample_bit_for_bit(step, whole, seed):
    # Reference: the sample pushed `whole` steps ago, itself. No interpolation
    # happens for a whole number of steps, so the value must be identical.
    rng = np.random.default_rng(seed)
    samples = rng.normal(size=(whole + 10, 3, 2))
    line = DelayLine(3, 2, 1, whole * step, step)
    for sample in samples:
        line.push(sample, np.zeros((3, 1), dtype=np.int64))
    got, _ = line.read()
    assert line.exact
    np.testing.assert_array_equal(got, samples[-1 - whole])


def test_zero_delay_equals_no_buffer():
    # Reference: with θ = 0 the controller must see the current sample unchanged.
    rng = np.random.default_rng(1)
    line = DelayLine(4, 3, 2, 0.0, 0.1)
    for _ in range(5):
        cont = rng.normal(size=(4, 3))
        held = rng.integers(0, 9, size=(4, 2))
        line.push(cont, held)
        got_c, got_h = line.read()
        np.testing.assert_array_equal(got_c, cont)
        np.testing.assert_array_equal(got_h, held)


def test_held_channels_take_the_older_sample_and_never_blend_two_targets():
    # θ = 1.5 steps. Samples: target 7 with value 10 at t = 0, 1; target 8 with
    # value 20 from t = 2. At t = 3 the reading is from t = 1.5: between a
    # target-7 and a target-8 sample, so the older (target 7, value 10) is used.
    line = DelayLine(1, 1, 1, 0.15, 0.1, target_channel=0)
    for value, target in [(10.0, 7), (10.0, 7), (20.0, 8), (20.0, 8)]:
        line.push(np.array([[value]]), np.array([[target]]))
    cont, held = line.read()
    assert held[0, 0] == 7
    assert cont[0, 0] == 10.0
    # One step later (reading from t = 2.5): both bracketing samples are target 8.
    line.push(np.array([[20.0]]), np.array([[8]]))
    cont, held = line.read()
    assert (held[0, 0], cont[0, 0]) == (8, 20.0)


def test_fill_sets_the_history_before_the_first_push():
    # The history entry k becomes the sample k + 1 steps old after the first push.
    line = DelayLine(1, 1, 1, 0.2, 0.1, target_channel=None)
    history = np.array([[[-1.0]], [[-2.0]], [[-3.0]], [[-4.0]]])  # 1, 2, 3, 4 steps before
    line.fill(slice(0, 1), history[: line.n_slots], np.zeros((line.n_slots, 1, 1), dtype=np.int64))
    line.push(np.array([[0.0]]), np.array([[0]]))
    assert line.read()[0][0, 0] == -2.0


def test_columns_and_arrays_push_the_same():
    a = DelayLine(2, 2, 1, 0.3, 0.1)
    b = DelayLine(2, 2, 1, 0.3, 0.1)
    for k in range(5):
        x, y = np.array([k, 2.0 * k]), np.array([-k, 1.0])
        a.push(np.column_stack([x, y]), np.zeros((2, 1), dtype=np.int64))
        b.push((x, y), (np.zeros(2, dtype=np.int64),))
    np.testing.assert_array_equal(a.read()[0], b.read()[0])


@pytest.mark.parametrize(
    ("delay", "step", "match"),
    [
        (0.005, 0.01, r"delay must be 0 or at least one step \(0.01 s\), got 0.005 s"),
        (-0.1, 0.1, r"delay must be >= 0 s, got -0.1"),
        (0.3, 0.0, r"step must be > 0 s, got 0.0"),
        (float("nan"), 0.1, r"delay must be finite"),
    ],
)
def test_bad_delays_are_refused_with_a_clear_message(delay, step, match):
    with pytest.raises(ParameterError, match=match):
        DelayLine(1, 1, 1, delay, step)


@pytest.mark.parametrize(
    ("delay", "step", "expected"),
    [(0.3, 0.01, (30, 0.0)), (0.3, 0.1, (3, 0.0)), (0.0, 0.1, (0, 0.0)), (0.1, 0.1, (1, 0.0))],
)
def test_float_ratios_close_to_integers_count_as_whole_steps(delay, step, expected):
    # 0.3/0.01 = 29.999999999999996 in floating point: still exactly 30 steps.
    assert delay_in_steps(delay, step) == expected
