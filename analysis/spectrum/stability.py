"""Stability of ACC parameter sets under sensing delay, by two independent methods.

* ``"lambertw"``: the matrix Lambert W rule -- the rightmost eigenvalue of
  ``S_k`` over branches ``k = 0, ±1`` (:mod:`analysis.spectrum.lambertw`). For
  non-commuting ``A`` and ``BK`` (the ACC follower) that this eigenvalue is
  the spectral abscissa is a conjecture, which is why it is checked here.
* ``"spectral"``: Chebyshev collocation of the infinitesimal generator with
  Newton refinement (:mod:`analysis.spectrum.spectral`), with a completeness bound.

A set is (asymptotically) stable when its rightmost characteristic root has a
negative real part. :func:`method_agreement` runs both over a catalogue and a
list of delays and names every set where they differ. :func:`delay_margin`
gives, per set, the largest delay for which it stays stable.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from acc_controller.catalogue import ParameterCatalogue, stable_without_delay
from acc_controller.validation import ParameterError, require_delay
from analysis.engine.acc_dde import delay_system
from analysis.spectrum.lambertw import BranchSolution, branch_index, solve_branch_rank_one
from analysis.spectrum.spectral import CharacteristicRoots, acc_characteristic_roots

__all__ = [
    "METHODS",
    "DEFAULT_BRANCHES",
    "AGREEMENT_DELAYS",
    "ROOT_MATCH_TOL",
    "StabilityResult",
    "SpectralStability",
    "LambertWStability",
    "DelayMargin",
    "Disagreement",
    "AgreementRow",
    "Agreement",
    "require_stable_without_delay",
    "stability_spectral",
    "stability_lambertw",
    "stability",
    "delay_margin",
    "compare_at",
    "method_agreement",
    "rightmost_real_curve",
]

METHODS = ("lambertw", "spectral", "both")
#: Branches of the Lambert W stability rule.
DEFAULT_BRANCHES = (0, 1, -1)
#: Delays (s) of the agreement study: 0 to 0.3 in steps of 0.05.
AGREEMENT_DELAYS = tuple(round(0.05 * j, 2) for j in range(7))
#: Two rightmost real parts (1/s) agree within ``ROOT_MATCH_TOL·(1 + |σ|)``.
ROOT_MATCH_TOL = 1e-8


@dataclass(frozen=True)
class StabilityResult:
    """Stability of M sets at one delay by one method; arrays of shape ``(M,)``.

    Attributes
    ----------
    method : str
        ``"spectral"`` or ``"lambertw"``.
    delay : float
        θ (s).
    stable : numpy.ndarray
        Bool: rightmost real part ``< 0`` (False where ``rightmost_real`` is NaN).
    rightmost_real : numpy.ndarray
        Rightmost real part found (1/s); NaN when the method found no root.
    rightmost_root : numpy.ndarray
        The root holding it (complex; of a conjugate pair, ``Im >= 0``).
    complete : numpy.ndarray
        Bool: the method vouches for the result (spectral: completeness
        bound met; Lambert W: every requested branch solved).
    note : tuple of str
        Per set: empty, or what is missing.
    """

    method: str
    delay: float
    stable: np.ndarray
    rightmost_real: np.ndarray
    rightmost_root: np.ndarray
    complete: np.ndarray
    note: tuple[str, ...]

    def __len__(self) -> int:
        return int(self.stable.shape[0])

    @property
    def n_stable(self) -> int:
        """Number of stable sets."""
        return int(self.stable.sum())

    @property
    def decided(self) -> np.ndarray:
        """Bool per set: the method found a rightmost root (else ``stable`` is False for want of an answer)."""
        return np.isfinite(self.rightmost_real)

    def verdicts(self) -> list[bool | None]:
        """Per set: stable (True/False), or None where the method found no root."""
        return [bool(s) if d else None for s, d in zip(self.stable, self.decided)]


@dataclass(frozen=True)
class SpectralStability(StabilityResult):
    """:class:`StabilityResult` of the spectral method, with its roots.

    Attributes
    ----------
    roots : CharacteristicRoots
    n_right_half_plane : numpy.ndarray
        Number of roots with ``Re s > 0`` per set, shape ``(M,)``.
    """

    roots: CharacteristicRoots = field(default=None, repr=False)
    n_right_half_plane: np.ndarray = field(default=None, repr=False)


@dataclass(frozen=True)
class LambertWStability(StabilityResult):
    """:class:`StabilityResult` of the Lambert W rule, with its branch solutions.

    Attributes
    ----------
    branches : tuple of int
        The branches used.
    solutions : tuple of BranchSolution
        One per branch.
    branch_of_rightmost : tuple of (int or None)
        Per set (length M): the branch whose ``S_k`` holds ``rightmost_root``
        (the first in ``branches`` order when several do); ``None`` when no
        branch holds it (every branch failed).
    max_residual : numpy.ndarray
        Largest ``‖S_k - A - BK e^{-S_k θ}‖_F`` over the solved branches, shape ``(M,)``.
    """

    branches: tuple[int, ...] = ()
    solutions: tuple[BranchSolution, ...] = field(default=(), repr=False)
    branch_of_rightmost: tuple[int | None, ...] = field(default=(), repr=False)
    max_residual: np.ndarray = field(default=None, repr=False)


@dataclass(frozen=True)
class DelayMargin:
    """Delay margins of M sets, arrays of shape ``(M,)``.

    Attributes
    ----------
    margin : numpy.ndarray
        Largest θ (s) such that the set is stable for every delay in
        ``[0, θ)``; ``inf`` when it is stable for every delay.
    crossing_frequency : numpy.ndarray
        ω (rad/s) of the root pair ``±iω`` on the imaginary axis at
        ``θ = margin``; NaN when the margin is infinite.
    """

    margin: np.ndarray
    crossing_frequency: np.ndarray


@dataclass(frozen=True)
class Disagreement:
    """One set on which the two methods differ at one delay.

    Attributes
    ----------
    set_index : int
    delay : float
        θ (s).
    kind : str
        ``"verdict"`` (stable by one method, unstable by the other),
        ``"rightmost root"`` (same verdict, different rightmost root) or
        ``"lambertw incomplete"`` (a branch failed; the verdict rests on the others).
    spectral_root, lambertw_root : complex
        Rightmost root by each method.
    explanation : str
        Which branch missed which root, or which branch failed and why.
    """

    set_index: int
    delay: float
    kind: str
    spectral_root: complex
    lambertw_root: complex
    explanation: str

    def to_json(self) -> dict:
        """JSON-ready dict."""
        return {
            "set": self.set_index,
            "delay": self.delay,
            "kind": self.kind,
            "spectral_rightmost": _complex_json(self.spectral_root),
            "lambertw_rightmost": _complex_json(self.lambertw_root),
            "explanation": self.explanation,
        }


@dataclass(frozen=True)
class AgreementRow:
    """Both methods over a catalogue at one delay.

    Attributes
    ----------
    delay : float
    n_sets, n_stable_spectral, n_stable_lambertw : int
    n_verdict_agree : int
        Sets with the same stable/unstable verdict.
    n_root_agree : int
        Sets whose rightmost real parts agree within :data:`ROOT_MATCH_TOL`.
    max_abscissa_difference : float
        Largest ``|σ_lambertw - σ_spectral|`` (1/s) over the sets where both found a root.
    max_residual : float
        Largest Lambert W residual over the solved branches.
    disagreements : tuple of Disagreement
    """

    delay: float
    n_sets: int
    n_stable_spectral: int
    n_stable_lambertw: int
    n_verdict_agree: int
    n_root_agree: int
    max_abscissa_difference: float
    max_residual: float
    disagreements: tuple[Disagreement, ...]


@dataclass(frozen=True)
class Agreement:
    """:func:`method_agreement`'s result: one :class:`AgreementRow` per delay."""

    rows: tuple[AgreementRow, ...]

    @property
    def disagreements(self) -> tuple[Disagreement, ...]:
        """Every disagreement, over all delays."""
        return tuple(d for row in self.rows for d in row.disagreements)


# ----------------------------------------------------------------------------- helpers


def _complex_json(z: complex) -> dict | None:
    z = complex(z)
    if not np.isfinite(z):
        return None
    return {"re": z.real, "im": z.imag}


def _describe_set(catalogue: ParameterCatalogue, i: int) -> str:
    p = catalogue.params(i)
    return f"ks={p.ks:g}, kv={p.kv:g}, ka={p.ka:g}, lag={p.lag:g}, time_gap={p.time_gap:g}"


def require_stable_without_delay(catalogue: ParameterCatalogue) -> None:
    """Raise :class:`ParameterError` naming the first set unstable at θ = 0 (Routh-Hurwitz)."""
    bad = np.flatnonzero(~stable_without_delay(catalogue))
    if bad.size:
        i = int(bad[0])
        raise ParameterError(
            f"set {i} ({_describe_set(catalogue, i)}) is unstable without delay "
            f"(Routh-Hurwitz at θ = 0 fails), so no delay keeps it stable and its delay margin "
            f"is undefined; {bad.size} of {len(catalogue)} set(s) are unstable at θ = 0"
        )


def _rightmost(roots: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Rightmost root per row (``Im >= 0`` of a pair) of a NaN-padded (M, r) array."""
    key = np.where(np.isfinite(roots), roots.real, -np.inf)
    best = key.max(axis=-1, keepdims=True)
    tie = np.isfinite(roots) & (key >= best - 1e-12 * (1 + np.abs(best)))
    score = np.where(tie, -np.abs(roots.imag) + 1e-9 * np.sign(roots.imag), -np.inf)
    j = np.argmax(score, axis=-1)
    root = np.take_along_axis(roots, j[:, None], axis=-1)[:, 0]
    root = np.where(np.isfinite(best[:, 0]), root, np.nan + 0j)
    root = np.where(root.imag < 0, np.conj(root), root)
    return root.real, root


# ----------------------------------------------------------------------------- the two methods


def stability_spectral(catalogue: ParameterCatalogue, delay: float) -> SpectralStability:
    """Stability of every set at ``delay`` by collocation + Newton (:mod:`analysis.spectrum.spectral`).

    Examples
    --------
    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER
    >>> r = stability_spectral(ParameterCatalogue.from_params(EXAMPLE_CONTROLLER), 0.3)
    >>> bool(r.stable[0]), round(float(r.rightmost_real[0]), 4)
    (True, -0.2335)
    """
    delay = require_delay(delay)
    roots = acc_characteristic_roots(catalogue, delay)
    sigma, root = _rightmost(roots.roots)
    note = tuple(
        "" if ok else f"collocation did not meet the completeness bound at {n} nodes"
        for ok, n in zip(roots.complete, roots.n_nodes)
    )
    n_rhp = (np.isfinite(roots.roots) & (roots.roots.real > 0)).sum(axis=-1)
    return SpectralStability(
        method="spectral",
        delay=delay,
        stable=np.nan_to_num(sigma, nan=np.inf) < 0,
        rightmost_real=sigma,
        rightmost_root=root,
        complete=roots.complete.copy(),
        note=note,
        roots=roots,
        n_right_half_plane=n_rhp,
    )


def stability_lambertw(
    catalogue: ParameterCatalogue,
    delay: float,
    branches: tuple[int, ...] = DEFAULT_BRANCHES,
    *,
    continuation_steps: int = 64,
) -> LambertWStability:
    """Stability of every set at ``delay`` by the Lambert W rule over ``branches``.

    The rightmost real part is the largest real part of the eigenvalues of
    ``S_k`` over the branches that solved (residual checked); a set where a
    branch failed is marked incomplete and its note names the branch and why.
    At θ = 0 only the principal branch exists (``S_0 = A + BK``).
    ``continuation_steps = 0`` leaves out the delay continuation of
    :func:`~analysis.spectrum.lambertw.solve_branch_rank_one` (Newton from the
    commuting and identity starts only, as usually done in the literature).

    Examples
    --------
    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER
    >>> r = stability_lambertw(ParameterCatalogue.from_params(EXAMPLE_CONTROLLER), 0.3)
    >>> bool(r.stable[0]), round(float(r.rightmost_real[0]), 4), r.branch_of_rightmost[0]
    (True, -0.2335, 0)
    """
    delay = require_delay(delay)
    branches = tuple(int(k) for k in branches)
    if delay == 0:
        branches = (0,)
    system = delay_system(catalogue)
    solutions = tuple(
        solve_branch_rank_one(system.A, system.B, system.K, delay, k, continuation_steps=continuation_steps)
        for k in branches
    )
    eig = np.concatenate([s.eigenvalues for s in solutions], axis=-1)
    sigma, root = _rightmost(eig)
    owner: list[int | None] = [None] * len(catalogue)
    for s in reversed(solutions):
        holds = (np.abs(s.eigenvalues - root[:, None]) <= 1e-9 * (1 + np.abs(root[:, None]))) | (
            np.abs(s.eigenvalues - np.conj(root[:, None])) <= 1e-9 * (1 + np.abs(root[:, None]))
        )
        for i in np.flatnonzero(holds.any(axis=-1)):
            owner[i] = int(s.branch)
    complete = np.all([s.success for s in solutions], axis=0)
    notes = []
    for i in range(len(catalogue)):
        failed = [s for s in solutions if not s.success[i]]
        notes.append("; ".join(f"branch {s.branch} failed: {s.message[i]}" for s in failed) if failed else "")
    residuals = np.stack([np.where(s.success, s.residual, -np.inf) for s in solutions])
    max_residual = residuals.max(axis=0)
    max_residual = np.where(np.isfinite(max_residual), max_residual, np.nan)
    return LambertWStability(
        method="lambertw",
        delay=delay,
        stable=np.nan_to_num(sigma, nan=np.inf) < 0,
        rightmost_real=sigma,
        rightmost_root=root,
        complete=complete,
        note=tuple(notes),
        branches=branches,
        solutions=solutions,
        branch_of_rightmost=tuple(owner),
        max_residual=max_residual,
    )


def stability(catalogue: ParameterCatalogue, delay: float, method: str = "spectral") -> StabilityResult:
    """:func:`stability_spectral` or :func:`stability_lambertw` by name."""
    if method == "spectral":
        return stability_spectral(catalogue, delay)
    if method == "lambertw":
        return stability_lambertw(catalogue, delay)
    raise ParameterError(f"method must be 'lambertw' or 'spectral', got {method!r}")


# ----------------------------------------------------------------------------- delay margin


def delay_margin(catalogue: ParameterCatalogue) -> DelayMargin:
    """Largest delay for which each set stays stable.

    Parameters
    ----------
    catalogue : ParameterCatalogue
        Every set must be stable at θ = 0.

    Returns
    -------
    DelayMargin

    Raises
    ------
    ParameterError
        When a set is unstable without delay (its margin is undefined).

    Notes
    -----
    Roots reach the imaginary axis only where ``|p(iω)| = |q(iω)|`` with
    ``p(s) = T_L s³ + s²`` and ``q(s) = ka s² - (kv + τ ks) s - ks``, i.e. at
    the positive roots ``Ω = ω²`` of the cubic

        T_L² Ω³ + (1 - ka²) Ω² - (2 ka ks + (kv + τ ks)²) Ω - ks² = 0,

    at the delays ``θ = (arg(q(iω)/p(iω)) mod 2π)/ω`` (``e^{-iωθ} = p/q``).
    ``s = 0`` is never a root (``p(0) - q(0) = ks``). Since the set is stable
    at θ = 0 and the equation is retarded (roots enter from ``Re s = -∞``
    only), it stays stable up to the smallest such delay. Stability may return
    at larger delays; the margin is the first loss.

    Examples
    --------
    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER
    >>> m = delay_margin(ParameterCatalogue.from_params(EXAMPLE_CONTROLLER))
    >>> round(float(m.margin[0]), 4), round(float(m.crossing_frequency[0]), 4)
    (0.8769, 2.3871)
    """
    require_stable_without_delay(catalogue)
    lag, ka, ks = catalogue.lag, catalogue.ka, catalogue.ks
    c = catalogue.kv + catalogue.time_gap * catalogue.ks
    coeff = np.stack([lag**2, 1 - ka**2, -(2 * ka * ks + c**2), -(ks**2)], axis=-1)
    coeff = coeff / coeff[:, :1]
    comp = np.zeros((len(catalogue), 3, 3))
    comp[:, 0, :] = -coeff[:, 1:]
    comp[:, 1, 0] = comp[:, 2, 1] = 1.0
    Omega = np.linalg.eigvals(comp)
    positive = (np.abs(Omega.imag) <= 1e-10 * (1 + np.abs(Omega))) & (Omega.real > 0)
    omega = np.sqrt(np.where(positive, Omega.real, np.nan))
    s = 1j * omega
    p = lag[:, None] * s**3 + s**2
    q = ka[:, None] * s**2 - c[:, None] * s - ks[:, None]
    with np.errstate(invalid="ignore"):
        theta = np.mod(np.angle(q / p), 2 * np.pi) / omega
    theta = np.where(positive, theta, np.inf)
    j = np.argmin(theta, axis=-1)
    margin = np.take_along_axis(theta, j[:, None], axis=-1)[:, 0]
    freq = np.where(np.isfinite(margin), np.take_along_axis(omega, j[:, None], axis=-1)[:, 0], np.nan)
    return DelayMargin(margin=margin, crossing_frequency=freq)


# ----------------------------------------------------------------------------- agreement


def _explain(i: int, sp: SpectralStability, lw: LambertWStability, lag: np.ndarray) -> tuple[str, str]:
    """Kind and explanation of a disagreement on set ``i``."""
    s_root = complex(sp.rightmost_root[i])
    held = "; ".join(
        f"S_{s.branch} holds {_fmt_roots(s.eigenvalues[i])}"
        if s.success[i]
        else f"S_{s.branch} failed ({s.message[i]})"
        for s in lw.solutions
    )
    verdict = bool(sp.stable[i]) != bool(lw.stable[i])
    match = _roots_match(sp.rightmost_real[i], lw.rightmost_real[i])
    if not verdict and match:
        solved = "; ".join(
            f"S_{s.branch} holds {_fmt_roots(s.eigenvalues[i])}" for s in lw.solutions if s.success[i]
        )
        return (
            "lambertw incomplete",
            f"{lw.note[i]}; the solved branches still hold the rightmost root: {solved}",
        )
    kind = "verdict" if verdict else "rightmost root"
    lines = [f"spectral rightmost root {_fmt(s_root)} is in no S_k, k in {list(lw.branches)} ({held})"]
    if not sp.complete[i]:
        lines.append(f"spectral: {sp.note[i]}")
    # On the rank-one path trace(W_k) = θ(Σλ - trace A): the branch on which a
    # solution holding the missed root would sit, if it replaced the rightmost
    # eigenvalue of the first solved S_k.
    for s in lw.solutions:
        if s.success[i] and lw.delay > 0 and np.isfinite(s_root):
            ev = s.eigenvalues[i]
            j = int(np.argmax(ev.real))
            w = lw.delay * (s_root + np.delete(ev, j).sum() + 1.0 / lag[i])
            lines.append(
                f"replacing {_fmt(ev[j])} in S_{s.branch} by it gives a solution on branch "
                f"{int(branch_index(np.array(w)))}"
            )
            break
    return kind, "; ".join(lines)


def _fmt(z: complex) -> str:
    z = complex(z)
    if not np.isfinite(z):
        return "none"
    if abs(z.imag) < 1e-12:
        return f"{z.real:.6g}"
    return f"{z.real:.6g}{z.imag:+.6g}i"


def _fmt_roots(ev: np.ndarray) -> str:
    return "{" + ", ".join(_fmt(z) for z in ev) + "}"


def _roots_match(a: float, b: float) -> bool:
    return bool(np.isfinite(a) and np.isfinite(b) and abs(a - b) <= ROOT_MATCH_TOL * (1 + abs(a)))


def compare_at(
    catalogue: ParameterCatalogue,
    delay: float,
    branches: tuple[int, ...] = DEFAULT_BRANCHES,
    *,
    continuation_steps: int = 64,
) -> tuple[SpectralStability, LambertWStability, AgreementRow]:
    """Both methods at one delay: ``(spectral, lambertw, AgreementRow)``.

    A set is listed as a :class:`Disagreement` when the verdicts differ, when
    the rightmost real parts differ by more than :data:`ROOT_MATCH_TOL`, or
    when a Lambert W branch failed.
    """
    sp = stability_spectral(catalogue, delay)
    lw = stability_lambertw(catalogue, delay, branches, continuation_steps=continuation_steps)
    verdict = (sp.stable == lw.stable) & sp.decided & lw.decided  # no answer agrees with nothing
    match = np.array([_roots_match(a, b) for a, b in zip(sp.rightmost_real, lw.rightmost_real)])
    both = np.isfinite(sp.rightmost_real) & np.isfinite(lw.rightmost_real)
    diff = np.abs(sp.rightmost_real - lw.rightmost_real)
    disagreements = []
    for i in np.flatnonzero(~verdict | ~match | ~lw.complete):
        kind, text = _explain(int(i), sp, lw, catalogue.lag)
        disagreements.append(
            Disagreement(
                int(i), float(delay), kind, complex(sp.rightmost_root[i]), complex(lw.rightmost_root[i]), text
            )
        )
    res = lw.max_residual
    row = AgreementRow(
        delay=float(delay),
        n_sets=len(catalogue),
        n_stable_spectral=sp.n_stable,
        n_stable_lambertw=lw.n_stable,
        n_verdict_agree=int(verdict.sum()),
        n_root_agree=int(match.sum()),
        max_abscissa_difference=float(diff[both].max()) if both.any() else float("nan"),
        max_residual=float(np.nanmax(res)) if np.isfinite(res).any() else float("nan"),
        disagreements=tuple(disagreements),
    )
    return sp, lw, row


def method_agreement(
    catalogue: ParameterCatalogue,
    delays: tuple[float, ...] = AGREEMENT_DELAYS,
    branches: tuple[int, ...] = DEFAULT_BRANCHES,
) -> Agreement:
    """Both methods over ``catalogue`` at each delay (default θ = 0, 0.05, ..., 0.3 s).

    Examples
    --------
    >>> from acc_controller.parameters import EXAMPLE_CONTROLLER
    >>> a = method_agreement(ParameterCatalogue.from_params(EXAMPLE_CONTROLLER), (0.1, 0.3))
    >>> [(r.delay, r.n_verdict_agree, r.n_root_agree) for r in a.rows]
    [(0.1, 1, 1), (0.3, 1, 1)]
    """
    return Agreement(rows=tuple(compare_at(catalogue, d, branches)[2] for d in delays))


def rightmost_real_curve(catalogue: ParameterCatalogue, delays: np.ndarray) -> np.ndarray:
    """Spectral abscissa (1/s) of every set at every delay, shape ``(M, len(delays))``."""
    delays = np.asarray(delays, dtype=float)
    return np.stack([stability_spectral(catalogue, float(d)).rightmost_real for d in delays], axis=-1)
