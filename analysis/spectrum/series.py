"""The follower's response as a series over characteristic roots.

The controller acts on the state relative to the vehicle the sensor reports,
``x_m = [Δs, Δv, a_f]`` (original leader before paper time ``-φ``, cut-in
vehicle after). That state obeys one linear delay equation for ``t >= t_start``,

    x_m'(t) = A x_m(t) + Ad x_m(t - θ) + D a_m(t) + J δ(t + φ),   Ad = B K,

with the constant-speed history on ``[t_start - θ, t_start]`` (docs/design.md §2.3),
``a_m`` the reported vehicle's piecewise-constant acceleration and ``J`` the
jump of the reported spacing and speed difference when the sensor switches
at ``-φ`` (``linear`` response only). With ``Δ(s) = sI - A - Ad e^{-sθ}`` and,
at each simple characteristic root λ, the residue
``R_λ = v wᵀ / (wᵀ Δ'(λ) v)`` (``Δ(λ) v = 0``, ``wᵀ Δ(λ) = 0``), the Laplace
transform inverts to (Bellman & Cooke 1963, ch. 6; Hale & Verduyn Lunel 1993, §1.6):

* free response from the history ``φ``, with ``t_0 = t_start``:
  ``Σ_λ e^{λ(t - t_0)} R_λ [φ(t_0) + Ad ∫_{-θ}^{0} e^{-λ(η + θ)} φ(t_0 + η) dη]``;
* forced response of each step ``Δa_j`` of ``a_m`` at ``t_j``, using the
  ``s = 0`` residue: ``Δa_j [Δ(0)⁻¹ + Σ_λ e^{λ(t - t_j)} R_λ / λ] D``;
* response to the sensor switch: ``Σ_λ e^{λ(t + φ)} R_λ J`` for ``t > -φ``.

Truncating the sum to the roots of smallest modulus gives the series
solution; its error decays with the number of roots for ``t - t_0 >= θ``
(and ``θ`` after each jump), see the README table. The linear model is the
one solved: a follower that would stop is not held at standstill (a warning
says so); use :mod:`analysis.engine.exact` for that.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np

from acc_controller.catalogue import ParameterCatalogue
from acc_controller.parameters import ControllerParams
from acc_controller.validation import ParameterError
from analysis.engine.acc_dde import delay_system
from analysis.engine.tracks import build_track
from analysis.spectrum.spectral import acc_characteristic_roots
from sumo_scenarios.scenario import Scenario

__all__ = ["SeriesSolution", "series_roots", "root_residues", "series_solution", "DEFAULT_TERMS"]

#: Default number of roots in the series.
DEFAULT_TERMS = 40


@dataclass(frozen=True)
class SeriesSolution:
    """The truncated series on a time grid; arrays of shape ``(n,)`` unless stated.

    Attributes
    ----------
    t : numpy.ndarray
        Paper time (s).
    state : numpy.ndarray
        ``[Δs, Δv, a_f]`` relative to the cut-in vehicle, shape ``(3, n)``.
    spacing : numpy.ndarray
        Front-to-front spacing to the cut-in vehicle (m).
    gap : numpy.ndarray
        ``spacing`` minus the cut-in vehicle's length (m).
    follower_position, follower_speed, follower_accel : numpy.ndarray
        m (front at 0 at the start), m/s, m/s².
    roots : numpy.ndarray
        The characteristic roots summed over, complex, shape ``(R,)``.
    max_imaginary : float
        Largest imaginary part discarded when taking the real solution (a
        check that conjugate pairs are complete; round-off level).
    """

    t: np.ndarray
    state: np.ndarray
    spacing: np.ndarray
    gap: np.ndarray
    follower_position: np.ndarray
    follower_speed: np.ndarray
    follower_accel: np.ndarray
    roots: np.ndarray
    max_imaginary: float

    @property
    def n_terms(self) -> int:
        """Number of roots in the series."""
        return int(self.roots.shape[0])


def series_roots(controller: ControllerParams, delay: float, n_terms: int) -> np.ndarray:
    """The ``n_terms`` characteristic roots of smallest modulus, conjugate pairs kept whole.

    Every root with modulus below the returned largest one is included (the
    collocation disc is widened until it holds ``n_terms`` roots); a pair cut
    by ``n_terms`` is completed, so up to ``n_terms + 1`` roots are returned.

    Returns
    -------
    numpy.ndarray
        Complex, shape ``(R,)``, sorted by modulus.
    """
    if not (isinstance(n_terms, (int, np.integer)) and n_terms >= 1):
        raise ParameterError(f"n_terms must be an integer >= 1, got {n_terms!r}")
    catalogue = ParameterCatalogue.from_params(controller)
    if delay == 0:
        roots = acc_characteristic_roots(catalogue, 0.0).of_set(0)
        return roots[np.argsort(np.abs(roots))]
    # Pair j of the root chain has |Im s| ≈ 2πj/θ: n roots lie within about π(n + 2)/θ.
    radius = np.pi * (n_terms + 2) / delay + 20.0
    for _ in range(8):
        found = acc_characteristic_roots(catalogue, delay, radius=radius)
        roots = found.of_set(0)
        roots = roots[np.argsort(np.abs(roots), kind="stable")]
        inside = roots[np.abs(roots) <= radius]
        if inside.size > n_terms:
            break
        radius *= 2.0
    else:  # pragma: no cover - eight doublings always suffice for finite n_terms
        raise ParameterError(f"could not find {n_terms} characteristic roots")
    chosen = inside[:n_terms]
    last = chosen[-1]
    if abs(last.imag) > 1e-12 * (1 + abs(last)):
        partner = np.conj(last)
        if not np.any(np.abs(chosen - partner) <= 1e-9 * (1 + abs(last))):
            chosen = np.append(chosen, inside[np.argmin(np.abs(inside - partner))])
    return chosen


def root_residues(A: np.ndarray, Ad: np.ndarray, delay: float, roots: np.ndarray) -> np.ndarray:
    """Residues ``R_λ = v wᵀ / (wᵀ Δ'(λ) v)`` of ``Δ(s)⁻¹`` at simple roots; shape ``(R, n, n)``.

    Raises
    ------
    ParameterError
        When a root is not simple (``wᵀ Δ'(λ) v`` vanishes).
    """
    roots = np.asarray(roots, dtype=complex)
    n = A.shape[-1]
    ident = np.eye(n)
    e = np.exp(-roots * delay)[:, None, None]
    Dl = roots[:, None, None] * ident - A - Ad * e
    dD = ident + delay * Ad * e
    U, _, Vh = np.linalg.svd(Dl)
    v = np.conj(Vh[:, -1, :])
    w = np.conj(U[:, :, -1])
    denom = np.einsum("ri,rij,rj->r", w, dD, v)
    scale = np.linalg.norm(dD, axis=(-2, -1))
    if np.any(np.abs(denom) <= 1e-10 * scale):
        i = int(np.argmin(np.abs(denom) / scale))
        raise ParameterError(
            f"characteristic root {roots[i]:.6g} is not simple: the series over simple roots does not apply"
        )
    return v[:, :, None] * w[:, None, :] / denom[:, None, None]


def _exp_poly_integrals(lam: np.ndarray, ua: float, ub: float) -> tuple[np.ndarray, np.ndarray]:
    """``∫_{ua}^{ub} e^{-λu} du`` and ``∫_{ua}^{ub} u e^{-λu} du``."""
    ea, eb = np.exp(-lam * ua), np.exp(-lam * ub)
    e0 = (ea - eb) / lam
    e1 = (ea * (1 + lam * ua) - eb * (1 + lam * ub)) / lam**2
    return e0, e1


def series_solution(
    scenario: Scenario, times: np.ndarray | None = None, n_terms: int = DEFAULT_TERMS
) -> SeriesSolution:
    """The follower's trajectory as a sum over ``n_terms`` characteristic roots.

    Parameters
    ----------
    scenario : Scenario
        ``response.mode`` must be ``"linear"``.
    times : numpy.ndarray, optional
        Paper times (s); default the scenario's grid. Times before the start
        return the constant-speed history.
    n_terms : int
        Roots in the series (see :func:`series_roots`).

    Returns
    -------
    SeriesSolution

    Examples
    --------
    >>> from sumo_scenarios.files import load_scenario
    >>> sol = series_solution(load_scenario("table1"), np.array([1.0, 3.0]), n_terms=20)
    >>> np.round(sol.spacing, 3).tolist()
    [23.072, 18.056]
    """
    if scenario.response.mode != "linear":
        raise ParameterError(
            f"the series solution needs response.mode = 'linear', got {scenario.response.mode!r} "
            "(after the switch the max-braking follower is an ODE: use analysis.engine.exact)"
        )
    t = scenario.time.times() if times is None else np.asarray(times, dtype=float)
    c = scenario.controller
    theta = scenario.sensing.delay
    phi = scenario.sensing.anticipation
    t0, t_end = scenario.time.start, scenario.time.end
    t_last = max(t_end, float(t.max(initial=t0)))
    v_f0 = scenario.follower_speed
    tau, l0 = c.time_gap, c.standstill
    system = delay_system(ParameterCatalogue.from_params(c))
    A, Ad, D = system.A[0], system.Ad[0], system.D

    leader = build_track(0.0, v_f0 + scenario.leader.speed_difference, scenario.leader.accel, t0, t_last)
    cutin = build_track(0.0, v_f0 + scenario.cutin.speed_difference, scenario.cutin.accel, t0, t_last)
    s_l0, s_c0 = scenario.initial_spacing("leader"), scenario.initial_spacing("cutin")

    def relative(track, s0, times_):
        """Spacing and speed of a scripted vehicle relative to the follower's start frame."""
        p, v, a = track.state(np.asarray(times_, dtype=float))
        return s0 + p, v, a

    switch = -phi  # the sensor reports the cut-in vehicle from here on

    roots = series_roots(c, theta, n_terms)
    R = root_residues(A, Ad, theta, roots)

    # Free response from the history on [t0 - θ, t0]: piecewise linear in σ.
    def history_piece(which):
        m = scenario.leader if which == "leader" else scenario.cutin
        s0 = s_l0 if which == "leader" else s_c0
        value = np.array([s0 - v_f0 * tau - l0, m.speed_difference, 0.0])  # at σ = t0
        slope = np.array([m.speed_difference, 0.0, 0.0])
        return value, slope

    a_h, b_h = t0 - theta, t0
    if switch <= a_h:
        pieces = [(a_h, b_h, "cutin")]
    elif switch >= b_h:
        pieces = [(a_h, b_h, "leader")]
    else:
        pieces = [(a_h, switch, "leader"), (switch, b_h, "cutin")]
    x_start = history_piece(pieces[-1][2])[0]
    integral = np.zeros((roots.size, 3), dtype=complex)
    if theta > 0:
        for pa, pb, which in pieces:
            value, slope = history_piece(which)
            # φ(σ) = value + slope (σ - t0); u = σ - t0 + θ in [pa - t0 + θ, pb - t0 + θ]
            e0, e1 = _exp_poly_integrals(roots, pa - t0 + theta, pb - t0 + theta)
            integral += (value - slope * theta)[None, :] * e0[:, None] + slope[None, :] * e1[:, None]
    free = np.einsum("rij,rj->ri", R, x_start[None, :] + integral @ Ad.T)

    # Steps of the reported vehicle's acceleration for t >= t0.
    candidates = [t0] + [b for b in np.concatenate([leader.breakpoints, cutin.breakpoints]) if b > t0]
    if switch > t0:
        candidates.append(switch)
    step_times = np.array(sorted(set(float(x) for x in candidates if x <= t_last)))
    a_m = np.array(
        [
            (leader if tj < switch else cutin).state(np.array([tj]))[2][0] if np.isfinite(tj) else 0.0
            for tj in step_times
        ]
    )
    steps = np.diff(np.concatenate([[0.0], a_m]))
    static_gain = np.linalg.solve(-A - Ad, D)  # Δ(0)⁻¹ D
    step_modes = np.einsum("rij,j->ri", R, D) / roots[:, None]

    # The sensor switch after the start: an impulse J at -φ.
    jump_modes = None
    if switch > t0:
        pl, vl, _ = relative(leader, s_l0, [switch])
        pc, vc, _ = relative(cutin, s_c0, [switch])
        J = np.array([pc[0] - pl[0], vc[0] - vl[0], 0.0])
        jump_modes = np.einsum("rij,j->ri", R, J)

    after = t >= t0
    ta = t[after]
    with np.errstate(over="ignore", under="ignore"):
        x = np.einsum("nr,ri->ni", np.exp(np.outer(ta - t0, roots)), free)
        for tj, da in zip(step_times, steps):
            if da == 0.0:
                continue
            dt = ta - tj
            on = dt > 0
            resp = static_gain[None, :] + np.einsum(
                "nr,ri->ni", np.exp(np.outer(np.where(on, dt, 0.0), roots)), step_modes
            )
            x += np.where(on[:, None], da * resp, 0.0)
        if jump_modes is not None:
            dt = ta - switch
            on = dt >= 0  # x_m is right-continuous: the cut-in vehicle is reported from -φ on
            x += np.where(
                on[:, None],
                np.einsum("nr,ri->ni", np.exp(np.outer(np.where(on, dt, 0.0), roots)), jump_modes),
                0.0,
            )
    max_imag = float(np.abs(x.imag).max(initial=0.0))
    x_m = np.empty((t.size, 3))
    x_m[after] = x.real
    # History (t < t0): constant speeds, a_f = 0, relative to the reported vehicle.
    before = ~after
    if before.any():
        tb = t[before]
        for which in ("leader", "cutin"):
            sel = (tb < switch) if which == "leader" else (tb >= switch)
            value, slope = history_piece(which)
            x_m[np.flatnonzero(before)[sel]] = value + np.outer(tb[sel] - t0, slope)

    # Relative to the cut-in vehicle: add (x_c - x_l) where the sensor still reports the leader.
    pc, vc, _ = relative(cutin, s_c0, t)
    pl, vl, _ = relative(leader, s_l0, t)
    x_c = x_m.copy()
    early = t < switch
    x_c[early, 0] += pc[early] - pl[early]
    x_c[early, 1] += vc[early] - vl[early]
    follower_speed = vc - x_c[:, 1]
    spacing = x_c[:, 0] + tau * follower_speed + l0
    if np.any(follower_speed < -1e-9):
        k = int(np.argmax(follower_speed < -1e-9))
        warnings.warn(
            f"the series' follower speed turns negative at t = {t[k]:.3g} s: the linear model "
            "drives backwards where the simulation would stop; use analysis.engine.exact for standstill",
            stacklevel=2,
        )
    return SeriesSolution(
        t=t,
        state=x_c.T.copy(),
        spacing=spacing,
        gap=spacing - scenario.vehicle.length,
        follower_position=pc - spacing,
        follower_speed=follower_speed,
        follower_accel=x_c[:, 2],
        roots=roots,
        max_imaginary=max_imag,
    )
