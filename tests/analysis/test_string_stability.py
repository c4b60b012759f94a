"""String stability: the frequency sweep against a closed form and against a simulated platoon."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from acc_controller.controller import AccController, SensorReadings
from acc_controller.parameters import EXAMPLE_CONTROLLER, SensingParams
from acc_controller.validation import ParameterError
from analysis.spectrum.string_stability import speed_transfer, string_stability


def _double_integrator_peak(ks: float, kv: float, tau: float) -> float:
    """Closed form: peak of |G| for T_L → 0, θ = 0, ka = 0, G = (kv s + ks)/(s² + (kv + τ ks)s + ks).

    With x = ω², |G|² = (ks² + kv² x)/(x² + b x + ks²), b = (kv + τ ks)² − 2 ks; it exceeds 1 for
    some x > 0 iff b < kv² (the classic condition 2 kv τ + ks τ² >= 2 for string stability), and
    its maximum sits at the positive root of kv² x² + 2 ks² x − ks² (kv² − b) = 0.
    """
    b = (kv + tau * ks) ** 2 - 2.0 * ks
    if b >= kv**2:
        return 1.0
    x = ks * (-ks + math.sqrt(ks**2 + kv**2 * (kv**2 - b))) / kv**2
    return math.sqrt((ks**2 + kv**2 * x) / (x**2 + b * x + ks**2))


@pytest.mark.parametrize("tau", [0.8, 1.0, 1.1, 1.18, 1.5])
def test_the_peak_gain_without_lag_and_delay_equals_the_closed_form(tau):
    # 2·kv·τ + ks·τ² = 2.038 at τ = 1.18 (string stable), 1.877 at τ = 1.1 (not).
    params = dataclasses.replace(EXAMPLE_CONTROLLER, ka=0.0, lag=1e-7, time_gap=tau)
    result = string_stability(params, 0.0)
    expected = _double_integrator_peak(params.ks, params.kv, tau)
    assert result.peak_gain == pytest.approx(expected, rel=1e-6)
    assert result.string_stable == (2 * params.kv * tau + params.ks * tau**2 >= 2.0)


def _platoon_amplitudes(params, delay: float, omega: float, step: float, n_followers: int = 5) -> np.ndarray:
    """Speed amplitudes at ``omega`` of a leader (index 0) and its followers, simulated in time.

    The project's discrete controller (exact zero-order-hold lag, delay line) drives each
    follower behind the previous one; the leader's speed is 20 + 0.2·sin(ω t) m/s. Amplitudes are
    the Fourier coefficients at ω over the last 8 periods, after the start has died out (the
    slowest root of the example set decays at 0.23 1/s). At θ = 0 the controller holds the newest
    reading over the step, an extra delay of about step/2: hence the finer step there.
    """
    periods = 8
    n_steps = int(round(700.0 / step))
    controller = AccController(step, SensingParams(delay=delay))
    v0 = 20.0
    controller.add(np.full(n_followers, v0), params)
    spacing0 = params.standstill + params.time_gap * v0
    position = -spacing0 * np.arange(1, n_followers + 1, dtype=float)
    codes = np.arange(n_followers, dtype=np.int64)
    no_cutins = np.zeros(n_followers, dtype=np.int64)
    window = int(round(periods * 2 * math.pi / omega / step))
    speeds = np.empty((window, n_followers + 1))
    for k in range(n_steps):
        t = k * step
        lead_position = v0 * t + 0.2 * (1 - math.cos(omega * t)) / omega
        lead_speed = v0 + 0.2 * math.sin(omega * t)
        ahead = np.concatenate([[lead_position], position[:-1]])
        ahead_speed = np.concatenate([[lead_speed], controller.speed[:-1]])
        if k >= n_steps - window:
            speeds[k - (n_steps - window)] = np.concatenate([[lead_speed], controller.speed])
        before = controller.speed.copy()
        after = controller.step(SensorReadings(ahead - position, ahead_speed, codes, no_cutins))
        position = position + 0.5 * (before + after) * step
    t = (np.arange(n_steps - window, n_steps)) * step
    basis = np.exp(-1j * omega * t)
    return np.abs((speeds - speeds.mean(axis=0)).T @ basis) * 2 / window


@pytest.mark.parametrize(("delay", "step"), [(0.0, 0.01), (0.3, 0.05)])
def test_a_simulated_platoon_grows_by_the_peak_gain_per_vehicle(delay, step):
    # Second method: the time-domain controller, not the transfer function. A model with ka on
    # the undelayed acceleration would give 1.193 at θ = 0.3 s, one with τ·v_f undelayed 1.177.
    result = string_stability(EXAMPLE_CONTROLLER, delay)
    assert not result.string_stable
    amplitudes = _platoon_amplitudes(EXAMPLE_CONTROLLER, delay, result.peak_frequency, step)
    ratios = amplitudes[1:] / amplitudes[:-1]
    assert ratios == pytest.approx(np.full(ratios.size, result.peak_gain), rel=5e-4)


def test_a_string_stable_set_does_not_grow_a_wave():
    params = dataclasses.replace(EXAMPLE_CONTROLLER, ka=0.0)
    result = string_stability(params, 0.0)
    assert result.string_stable and result.peak_frequency == 0.0
    amplitudes = _platoon_amplitudes(params, 0.0, 0.25, step=0.01)
    gain = abs(complex(speed_transfer(params, 0.0, 0.25)))
    assert np.all(amplitudes[1:] / amplitudes[:-1] == pytest.approx(gain, rel=5e-4))
    assert gain < 1.0


def test_delay_makes_the_example_set_less_string_stable():
    gains = [string_stability(EXAMPLE_CONTROLLER, delay).peak_gain for delay in (0.0, 0.3, 0.6)]
    assert gains[0] > 1.0 and gains[0] < gains[1] < gains[2]


def test_a_set_unstable_at_the_delay_is_refused():
    # Its delay margin is 0.877 s (analysis.spectrum.stability.delay_margin): at 1 s a single
    # follower diverges and |G| means nothing.
    with pytest.raises(ParameterError, match="not asymptotically stable"):
        string_stability(EXAMPLE_CONTROLLER, 1.0)


def test_bad_input_is_named():
    with pytest.raises(ParameterError, match="delay"):
        string_stability(EXAMPLE_CONTROLLER, -0.1)
    with pytest.raises(ParameterError, match="params"):
        speed_transfer({"ks": 0.2}, 0.0, 1.0)
