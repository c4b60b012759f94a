"""String stability of the ACC law: how a leader's speed oscillation grows down a platoon.

The linear follower (``T_L·da_f/dt + a_f = u(t − θ)``, ``u = ks·(s − l0 − τ·v_f) + kv·(v_l − v_f)
+ ka·a_f``) answers its leader's speed through the transfer function

.. math::

    G(s) = \\frac{e^{-θs}(k_v s + k_s)}{T_L s^3 + s^2 + e^{-θs}\\,((k_v + τ k_s)s + k_s - k_a s^2)}

(its denominator is the characteristic function of :mod:`analysis.spectrum.stability`). A platoon
of such vehicles is string stable when ``|G(jω)| <= 1`` at every frequency: no oscillation of
the first vehicle grows from vehicle to vehicle. Where the peak gain exceeds 1, a small speed
wave at the peak frequency grows by that factor per vehicle, which in dense traffic ends in
stop-and-go waves and a lower discharge rate from queues (docs/network.md, "Why the corridor
jams"). ``G(0) = 1``: the follower matches a constant leader speed.

The gain is meaningful only for a set that is asymptotically stable at that delay:
:func:`string_stability` checks that first (:func:`analysis.spectrum.stability.stability_spectral`)
and refuses a set that is not.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.optimize import minimize_scalar

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import ControllerParams
from acc_controller.validation import ParameterError, require_delay
from analysis.spectrum.stability import stability_spectral

__all__ = ["StringStability", "speed_transfer", "string_stability", "PEAK_TOL"]

#: A peak gain within this of 1 counts as string stable (the sweep's own accuracy).
PEAK_TOL = 1e-9
#: Frequencies (rad/s) of the sweep: from well below any ACC's oscillation to well above its lag's.
_OMEGA_RANGE = (1e-4, 50.0)
_N_OMEGA = 4000


@dataclass(frozen=True)
class StringStability:
    """Peak of ``|G(jω)|`` for one parameter set and delay.

    Attributes
    ----------
    delay : float
        θ (s).
    peak_gain : float
        ``max_ω |G(jω)|`` (``>= 1``: ``G`` tends to 1 as ω → 0).
    peak_frequency : float
        The frequency (rad/s) of the peak; 0 when the gain never exceeds 1.
    string_stable : bool
        ``peak_gain <= 1 + PEAK_TOL``.
    """

    delay: float
    peak_gain: float
    peak_frequency: float
    string_stable: bool

    @property
    def peak_period_s(self) -> float:
        """Period (s) of the most amplified oscillation (inf when none is amplified)."""
        return 2.0 * np.pi / self.peak_frequency if self.peak_frequency > 0 else np.inf

    def amplification(self, vehicles: int) -> float:
        """Worst growth of a speed oscillation over ``vehicles`` followers, ``peak_gain ** vehicles``."""
        return float(self.peak_gain**vehicles)


def speed_transfer(params: ControllerParams, delay: float, omega: np.ndarray | float) -> np.ndarray:
    """``G(jω)``: the follower's speed answer to its leader's (complex, the shape of ``omega``).

    Parameters
    ----------
    params : ControllerParams
    delay : float
        θ (s), ``>= 0``.
    omega : float or ndarray
        Angular frequencies (rad/s).

    Examples
    --------
    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER
    >>> abs(complex(speed_transfer(EXAMPLE_CONTROLLER, 0.3, 1e-9)))  # a constant speed is matched
    1.0
    """
    if not isinstance(params, ControllerParams):
        raise ParameterError(f"params must be ControllerParams, got {params!r}")
    delay = require_delay(delay)
    s = 1j * np.asarray(omega, dtype=float)
    late = np.exp(-delay * s)
    ks, kv, ka, tau, lag = params.ks, params.kv, params.ka, params.time_gap, params.lag
    return late * (kv * s + ks) / (lag * s**3 + s**2 + late * ((kv + tau * ks) * s + ks - ka * s**2))


def string_stability(params: ControllerParams, delay: float) -> StringStability:
    """The peak gain of :func:`speed_transfer` over all frequencies, and where it is.

    A logarithmic sweep of ``[1e-4, 50]`` rad/s (grid spacing 0.3 %), refined around its largest
    value by a bounded scalar search. Above the sweep the gain falls as ``kv/(T_L·ω²)`` (the lag);
    below it, it is 1. A resonance narrower than the grid (a set close to instability) can be
    missed.

    Parameters
    ----------
    params : ControllerParams
    delay : float
        θ (s), ``>= 0``.

    Returns
    -------
    StringStability

    Raises
    ------
    ParameterError
        ``params`` is not asymptotically stable at ``delay`` (its rightmost characteristic root
        is not in the left half-plane): a single follower already diverges, and ``|G(jω)|``
        says nothing about a platoon.
    """
    if not isinstance(params, ControllerParams):
        raise ParameterError(f"params must be ControllerParams, got {params!r}")
    delay = require_delay(delay)
    check = stability_spectral(ParameterCatalogue.from_params([params]), delay)
    if not bool(check.stable[0]):
        raise ParameterError(
            f"the set is not asymptotically stable at delay {delay!r} s (rightmost root real part "
            f"{float(check.rightmost_real[0]):.3g} 1/s): string stability is undefined"
        )
    omega = np.geomspace(*_OMEGA_RANGE, _N_OMEGA)
    gain = np.abs(speed_transfer(params, delay, omega))
    k = int(np.argmax(gain))
    peak, where = float(gain[k]), float(omega[k])
    lo, hi = omega[max(k - 1, 0)], omega[min(k + 1, omega.size - 1)]
    if hi > lo:
        found = minimize_scalar(
            lambda w: -abs(complex(speed_transfer(params, delay, w))),
            bounds=(lo, hi),
            method="bounded",
            options={"xatol": 1e-10 * hi},
        )
        if -found.fun > peak:
            peak, where = float(-found.fun), float(found.x)
    stable = peak <= 1.0 + PEAK_TOL
    return StringStability(
        delay=float(delay),
        peak_gain=max(peak, 1.0),
        peak_frequency=0.0 if stable else where,
        string_stable=stable,
    )
