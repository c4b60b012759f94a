"""Matrix Lambert W and the branch matrices ``Q_k``, ``S_k`` of a linear delay equation.

For the single-delay linear system ``x'(t) = A x(t) + Ad x(t - θ)`` the matrix
Lambert W method (Asl & Ulsoy 2003; Yi, Nelson & Ulsoy 2010) writes each
branch ``k`` of the solution with the matrix

    S_k = W_k(Ad θ Q_k) / θ + A,

where ``Q_k`` solves ``W_k(Ad θ Q_k) e^{W_k(Ad θ Q_k) + A θ} = Ad θ``. That
equation is equivalent to ``S_k - A - Ad e^{-S_k θ} = 0``, so every eigenvalue
of ``S_k`` is a characteristic root of the delay equation. This module solves
for ``Q_k`` by Newton's method and **always** checks that residual itself:
root solvers report convergence here that they did not reach (docs/design.md §5.1).
A set whose residual exceeds the tolerance is reported as failed (its ``S``,
``Q`` and eigenvalues are NaN), never returned as a result.

Two paths evaluate the matrix Lambert W:

* rank one, ``Ad = b kᵀ`` (the ACC follower: ``Ad = B K``): ``H = Ad θ Q``
  satisfies ``H² = μ H`` with ``μ = trace(H)``, so ``W_k(H) = (W_k(μ)/μ) H``.
  Only ``q = Qᵀ k`` (``kᵀQ``, n numbers) matters; Newton runs on ``q``.
* full rank: ``W_k(H) = V diag(W_k(λ_i)) V⁻¹`` from the eigendecomposition
  ``H = V diag(λ_i) V⁻¹``; Newton runs on the n² entries of ``Q``.

An eigendecomposition of a rank-one ``H`` meets ``n - 1`` zero eigenvalues,
where ``W_k(0) = -∞`` off the principal branch; :func:`solve_branch` therefore
sends rank-one delay matrices to the closed form.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.special import lambertw as _scalar_lambertw

from acc_controller.validation import ParameterError, require_delay

__all__ = [
    "LambertWError",
    "BranchSolution",
    "RESIDUAL_TOL",
    "batched_expm",
    "matrix_lambertw",
    "rank_one_lambertw",
    "lambertw_residual",
    "branch_index",
    "solve_branch",
    "solve_branch_rank_one",
]

#: Default acceptance bound on ``‖S - A - Ad e^{-Sθ}‖_F`` (absolute).
RESIDUAL_TOL = 1e-10
#: Largest condition number of the eigenvector matrix the eigendecomposition path accepts.
EIGENVECTOR_COND_MAX = 1e10
#: Newton stops when ``‖F‖`` falls below this (relative to the size of the right-hand side).
_NEWTON_FTOL = 1e-14
_MAX_BACKTRACK = 8

# Padé-13 coefficients and the scaling threshold of Higham (2005), "The scaling
# and squaring method for the matrix exponential revisited", SIAM J. Matrix
# Anal. Appl. 26(4), Table 2.3.
_PADE13 = (
    64764752532480000.0,
    32382376266240000.0,
    7771770303897600.0,
    1187353796428800.0,
    129060195264000.0,
    10559470521600.0,
    670442572800.0,
    33522128640.0,
    1323241920.0,
    40840800.0,
    960960.0,
    16380.0,
    182.0,
    1.0,
)
_THETA13 = 5.371920351148152


class LambertWError(ValueError):
    """A matrix Lambert W or a branch solution does not exist or was not found."""


@dataclass(frozen=True)
class BranchSolution:
    """``Q_k`` and ``S_k`` of one branch for M systems.

    Attributes
    ----------
    branch : int
        The Lambert W branch k.
    delay : float
        θ (s).
    S : numpy.ndarray
        ``S_k``, complex, shape ``(M, n, n)``; NaN for sets that failed.
    Q : numpy.ndarray
        ``Q_k``, complex, shape ``(M, n, n)``; NaN for sets that failed. On
        the rank-one path only ``kᵀQ`` is determined; ``Q`` is the
        minimum-norm matrix with that product, ``Q = k qᵀ / (kᵀk)``.
    eigenvalues : numpy.ndarray
        Eigenvalues of ``S_k`` (characteristic roots), complex, shape
        ``(M, n)``, sorted by decreasing real part; NaN for failed sets.
    residual : numpy.ndarray
        ``‖S_k - A - Ad e^{-S_k θ}‖_F`` of the final iterate, shape ``(M,)``,
        also for failed sets (so the size of the failure is visible).
    success : numpy.ndarray
        Bool, shape ``(M,)``: the residual is finite and ``<= residual_tol``.
    iterations : numpy.ndarray
        Newton iterations used, shape ``(M,)``.
    message : tuple of str
        Per set: ``"converged"`` or why the solve failed.
    method : str
        ``"rank-one"``, ``"eigendecomposition"``, ``"zero-delay"`` or ``"mixed"``.
    """

    branch: int
    delay: float
    S: np.ndarray
    Q: np.ndarray
    eigenvalues: np.ndarray
    residual: np.ndarray
    success: np.ndarray
    iterations: np.ndarray
    message: tuple[str, ...]
    method: str

    def __len__(self) -> int:
        return int(self.success.shape[0])

    @property
    def failed(self) -> np.ndarray:
        """Indices of the sets whose solve failed, shape ``(F,)``."""
        return np.flatnonzero(~self.success)

    def raise_if_failed(self) -> BranchSolution:
        """Return ``self``, or raise :class:`LambertWError` naming the failed sets."""
        bad = self.failed
        if bad.size:
            i = int(bad[0])
            raise LambertWError(
                f"Lambert W branch {self.branch} at delay {self.delay!r} s failed for "
                f"{bad.size} of {len(self)} set(s); set {i}: {self.message[i]} "
                f"(residual {self.residual[i]:.3g})"
            )
        return self


# ----------------------------------------------------------------------------- small tools


def batched_expm(X: np.ndarray) -> np.ndarray:
    """Matrix exponential of a stack of small matrices, shape ``(..., n, n)``.

    Scaling and squaring with the degree-13 Padé approximant (Higham 2005),
    each matrix scaled by its own power of two; vectorized over the stack.
    Agrees with :func:`scipy.linalg.expm` to a few ulps times the condition
    of the problem and is several times faster on stacks of 3×3 matrices.
    """
    X = np.asarray(X)
    n = X.shape[-1]
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        norm = np.abs(X).sum(axis=-2).max(axis=-1)
        scale = np.ceil(np.log2(np.maximum(norm, 1e-300) / _THETA13))
        squarings = np.where(np.isfinite(norm), np.maximum(scale, 0), 0).astype(int)
        X = X / (2.0**squarings)[..., None, None]
        ident = np.eye(n)
        b = _PADE13
        X2 = X @ X
        X4 = X2 @ X2
        X6 = X2 @ X4
        U = X @ (
            X6 @ (b[13] * X6 + b[11] * X4 + b[9] * X2) + b[7] * X6 + b[5] * X4 + b[3] * X2 + b[1] * ident
        )
        V = X6 @ (b[12] * X6 + b[10] * X4 + b[8] * X2) + b[6] * X6 + b[4] * X4 + b[2] * X2 + b[0] * ident
        P, N = V + U, V - U
        finite = np.isfinite(P).all(axis=(-2, -1)) & np.isfinite(N).all(axis=(-2, -1))
        N = np.where(finite[..., None, None], N, ident)
        R = np.linalg.solve(N, np.where(finite[..., None, None], P, ident))
        R = np.where(finite[..., None, None], R, np.nan)
        for j in range(int(squarings.max(initial=0))):
            R = np.where((j < squarings)[..., None, None], R @ R, R)
    return R


def _w_over_mu(mu: np.ndarray, branch: int) -> np.ndarray:
    """``W_k(μ)/μ`` elementwise; the principal branch's limit 1 at μ = 0.

    Off the principal branch ``W_k(0) = -∞`` and the value is NaN at μ = 0.
    """
    mu = np.asarray(mu, dtype=complex)
    shape = mu.shape
    mu = mu.reshape(-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        out = np.asarray(_scalar_lambertw(mu, branch) / mu)
    if branch == 0:
        small = np.abs(mu) < 1e-4
        # W_0(x)/x = sum_n (-n)^(n-1) x^(n-1) / n!  (Corless et al. 1996, eq. 3.1)
        m = mu[small]
        out[small] = 1 - m + 1.5 * m**2 - (8.0 / 3.0) * m**3 + (125.0 / 24.0) * m**4 - 10.8 * m**5
    else:
        out[mu == 0] = np.nan
    return out.reshape(shape)


def rank_one_lambertw(b: np.ndarray, q: np.ndarray, branch: int = 0) -> np.ndarray:
    """``W_k(b qᵀ)`` of rank-one matrices by the closed form ``(W_k(μ)/μ)·b qᵀ``.

    Parameters
    ----------
    b, q : numpy.ndarray
        Shape ``(..., n)``; ``H = b qᵀ`` and ``μ = qᵀb = trace(H)``.
    branch : int
        Branch k.

    Returns
    -------
    numpy.ndarray
        Complex, shape ``(..., n, n)``.

    Notes
    -----
    ``H² = (qᵀb) H = μ H``, so every power series in ``H`` collapses to a
    scalar multiple of ``H`` and ``W_k(H) = (W_k(μ)/μ) H``; for μ = 0 the
    principal branch gives ``H`` and other branches do not exist.

    Raises
    ------
    LambertWError
        For ``μ = 0`` off the principal branch.

    Examples
    --------
    >>> import numpy as np
    >>> W = rank_one_lambertw(np.array([1.0, 0.0]), np.array([2.0, 5.0]))
    >>> W0 = complex(_scalar_lambertw(2.0))
    >>> bool(np.allclose(W, (W0 / 2.0) * np.array([[2.0, 5.0], [0.0, 0.0]])))
    True
    """
    b = np.asarray(b)
    q = np.asarray(q)
    mu = np.einsum("...i,...i->...", q, b)
    c = _w_over_mu(mu, branch)
    if np.any(~np.isfinite(c)):
        raise LambertWError(
            f"W_{branch} of a rank-one matrix with trace 0 does not exist (W_k(0) = -inf for k != 0)"
        )
    return c[..., None, None] * (b[..., :, None] * q[..., None, :])


def _matrix_lambertw(H: np.ndarray, branch: int) -> tuple[np.ndarray, np.ndarray]:
    """Eigendecomposition W_k of a stack; returns (W, ok) with NaN where not ok."""
    lam, V = np.linalg.eig(H)
    n = H.shape[-1]
    scale = np.maximum(np.abs(lam).max(axis=-1), 1e-300)
    ok = np.isfinite(lam).all(axis=-1)
    if branch != 0:
        ok &= (np.abs(lam) > 1e-12 * scale[..., None]).all(axis=-1)
    with np.errstate(invalid="ignore", over="ignore"):
        cond = np.linalg.cond(np.where(ok[..., None, None], V, np.eye(n)))
    ok &= cond < EIGENVECTOR_COND_MAX
    lam = np.where(ok[..., None], lam, 1.0)
    V = np.where(ok[..., None, None], V, np.eye(n))
    w = _scalar_lambertw(lam, branch)
    W = np.linalg.solve(np.swapaxes(V, -1, -2), np.swapaxes(V * w[..., None, :], -1, -2))
    W = np.swapaxes(W, -1, -2)
    return np.where(ok[..., None, None], W, np.nan), ok


def matrix_lambertw(H: np.ndarray, branch: int = 0) -> np.ndarray:
    """``W_k(H)`` by eigendecomposition, ``V diag(W_k(λ_i)) V⁻¹``; shape ``(..., n, n)``.

    Parameters
    ----------
    H : numpy.ndarray
        Shape ``(..., n, n)``; must be diagonalizable (eigenvector condition
        number below :data:`EIGENVECTOR_COND_MAX`) and, off the principal
        branch, nonsingular.
    branch : int
        Branch k, applied to every eigenvalue (the convention of Asl & Ulsoy).

    Raises
    ------
    LambertWError
        When ``H`` is defective (or nearly so) or singular with ``k != 0``.

    Examples
    --------
    >>> import numpy as np
    >>> H = np.diag([1.0, -0.2])
    >>> bool(np.allclose(matrix_lambertw(H), np.diag(_scalar_lambertw([1.0, -0.2]))))
    True
    """
    H = np.asarray(H, dtype=complex)
    if H.ndim < 2 or H.shape[-1] != H.shape[-2]:
        raise LambertWError(f"matrix Lambert W needs square matrices, got shape {H.shape}")
    W, ok = _matrix_lambertw(H, branch)
    if not np.all(ok):
        raise LambertWError(
            f"W_{branch} by eigendecomposition needs a diagonalizable matrix"
            + (" without zero eigenvalues" if branch != 0 else "")
            + "; use rank_one_lambertw for rank-one matrices"
        )
    return W


def lambertw_residual(S: np.ndarray, A: np.ndarray, Ad: np.ndarray, delay: float) -> np.ndarray:
    """``‖S - A - Ad e^{-Sθ}‖_F`` for stacks of shape ``(..., n, n)``; shape ``(...)``."""
    R = S - A - Ad @ batched_expm(-delay * np.asarray(S))
    with np.errstate(invalid="ignore", over="ignore"):
        out = np.linalg.norm(R, axis=(-2, -1))
    return np.where(np.isfinite(out), out, np.inf)


def branch_index(w: np.ndarray, k_max: int = 50) -> np.ndarray:
    """The Lambert W branch whose range holds ``w``: the k with ``W_k(w e^w) = w``.

    Parameters
    ----------
    w : numpy.ndarray
        Complex, any shape.
    k_max : int
        Branches ``-k_max..k_max`` are searched.

    Returns
    -------
    numpy.ndarray
        Integer array of the shape of ``w``; ``k_max + 1`` where none matched
        (within ``1e-8·(1 + |w|)``, e.g. on a branch cut's far side of round-off).

    Notes
    -----
    On the rank-one path ``trace(W_k(H)) = W_k(μ)``, and ``trace(W_k(H)) =
    θ·trace(S_k - A) = θ(Σλ_i - trace A)``: the branch of a solution is the
    branch holding θ times the sum of its roots minus ``trace A``. This is how
    roots found by another method are assigned to branches.

    Examples
    --------
    >>> int(branch_index(np.array(0.5))), int(branch_index(np.array(-2.0 + 7.0j)))
    (0, 1)
    """
    w = np.asarray(w, dtype=complex)
    z = w * np.exp(w)
    out = np.full(w.shape, k_max + 1, dtype=int)
    best = np.full(w.shape, np.inf)
    for k in range(-k_max, k_max + 1):
        with np.errstate(invalid="ignore", over="ignore"):
            err = np.abs(_scalar_lambertw(z, k) - w)
        hit = (err <= 1e-8 * (1 + np.abs(w))) & (err < best)
        out[hit] = k
        best[hit] = err[hit]
    return out


# ----------------------------------------------------------------------------- Newton core


def _newton(residual_fn, z0: np.ndarray, rhs_scale: np.ndarray, max_iter: int):
    """Batched complex Newton with a forward-difference Jacobian and backtracking.

    ``residual_fn(z, idx)`` returns F for the sets ``idx`` (shape ``(len(idx), m)``,
    NaN where undefined). Returns ``(z, iterations)``; convergence is judged by
    the caller on its own residual, never by this loop.
    """
    z = np.array(z0, dtype=complex)
    n_sets, m = z.shape
    iterations = np.zeros(n_sets, dtype=int)
    idx = np.arange(n_sets)
    F = residual_fn(z, idx)
    norm = np.linalg.norm(F, axis=-1)
    active = np.isfinite(norm) & (norm > _NEWTON_FTOL * rhs_scale)
    for _ in range(max_iter):
        act = np.flatnonzero(active)
        if act.size == 0:
            break
        za, Fa = z[act], F[act]
        h = 1e-7 * np.maximum(1.0, np.abs(za))
        J = np.empty((act.size, Fa.shape[-1], m), dtype=complex)
        for j in range(m):
            dz = np.zeros_like(za)
            dz[:, j] = h[:, j]
            J[:, :, j] = (residual_fn(za + dz, act) - Fa) / h[:, j : j + 1]
        good = np.isfinite(J).all(axis=(1, 2))
        with np.errstate(invalid="ignore"):
            cond = np.linalg.cond(np.where(good[:, None, None], J, np.eye(m)))
        good &= cond < 1e14
        step = np.zeros_like(za)
        if good.any():
            step[good] = np.linalg.solve(J[good], Fa[good][..., None])[..., 0]
        # Backtracking: halve the step until ||F|| decreases.
        t = np.ones(act.size)
        accepted = np.zeros(act.size, dtype=bool)
        z_new, F_new = za.copy(), Fa.copy()
        for _ in range(_MAX_BACKTRACK):
            todo = good & ~accepted
            if not todo.any():
                break
            w = np.flatnonzero(todo)
            trial = za[w] - t[w, None] * step[w]
            Ft = residual_fn(trial, act[w])
            nt = np.linalg.norm(Ft, axis=-1)
            better = np.isfinite(nt) & (nt < norm[act[w]])
            z_new[w[better]], F_new[w[better]] = trial[better], Ft[better]
            accepted[w[better]] = True
            t[w[~better]] *= 0.5
        z[act], F[act] = z_new, F_new
        iterations[act] += 1
        norm[act] = np.linalg.norm(F_new, axis=-1)
        small_step = np.linalg.norm(step, axis=-1) <= 1e-15 * np.maximum(1.0, np.linalg.norm(za, axis=-1))
        active[act] = accepted & ~small_step & (norm[act] > _NEWTON_FTOL * rhs_scale[act])
    return z, iterations


# ----------------------------------------------------------------------------- branch solves


def _as_stack(name: str, X: np.ndarray, ndim: int) -> np.ndarray:
    X = np.asarray(X)
    if X.ndim == ndim - 1:
        X = X[None]
    if X.ndim != ndim:
        raise ParameterError(f"{name} must have {ndim - 1} or {ndim} dimensions, got shape {X.shape}")
    if not np.all(np.isfinite(X)):
        raise ParameterError(f"{name} must be finite")
    return X


def _finish(branch, delay, A, Ad, S, Q, iterations, residual_tol, method, messages=None, starts_used=None):
    residual = lambertw_residual(S, A, Ad, delay)
    success = np.isfinite(residual) & (residual <= residual_tol)
    msgs = []
    for i in range(len(residual)):
        if success[i]:
            msgs.append("converged" if starts_used is None else f"converged from the {starts_used[i]}")
        elif messages is not None and messages[i]:
            msgs.append(messages[i])
        else:
            msgs.append(
                f"Newton stopped after {iterations[i]} iteration(s) with residual "
                f"{residual[i]:.3g} > {residual_tol:.3g}"
            )
    nan = np.nan + 0j
    S = np.where(success[:, None, None], S, nan)
    Q = np.where(success[:, None, None], Q, nan)
    eig = np.full(S.shape[:2], nan)
    if success.any():
        ev = np.linalg.eigvals(S[success])
        order = np.lexsort((-ev.imag, -ev.real), axis=-1)
        eig[success] = np.take_along_axis(ev, order, axis=-1)
    return BranchSolution(
        branch=int(branch),
        delay=float(delay),
        S=S,
        Q=Q,
        eigenvalues=eig,
        residual=residual,
        success=success,
        iterations=np.asarray(iterations, dtype=int),
        message=tuple(msgs),
        method=method,
    )


def _zero_delay(A, Ad, branch, method="zero-delay"):
    n_sets, n, _ = A.shape
    if branch == 0:
        S = (A + Ad).astype(complex)
        return _finish(
            0, 0.0, A, Ad, S, np.broadcast_to(np.eye(n), S.shape), np.zeros(n_sets), RESIDUAL_TOL, method
        )
    nan = np.full((n_sets, n, n), np.nan + 0j)
    msg = f"branch {branch} does not exist at zero delay (an ODE: all n roots are eigenvalues of A + Ad)"
    return BranchSolution(
        branch=int(branch),
        delay=0.0,
        S=nan,
        Q=nan.copy(),
        eigenvalues=np.full((n_sets, n), np.nan + 0j),
        residual=np.full(n_sets, np.inf),
        success=np.zeros(n_sets, dtype=bool),
        iterations=np.zeros(n_sets, dtype=int),
        message=(msg,) * n_sets,
        method=method,
    )


#: Smallest continuation step, as a fraction of the equal step ``θ/steps``, before a set is given up.
_MIN_STEP_FRACTION = 1.0 / 64.0
#: Most solves of the adaptive continuation per set (set 128 of the shipped catalogue needs 50 at 1.5 s).
_MAX_REFINE_SOLVES = 64
#: Most (vectorized) solves of the adaptive continuation per continuation, in units of its equal
#: steps: it costs at most about as much again as the equal-step continuation. Where every set
#: fails (θ = 100 s) it would otherwise take minutes; with it the shipped catalogue takes 15.6
#: instead of 9.2 s (``cutin-acc stability --method lambertw --delay 100``).
_REFINE_BUDGET = 1


def _continuation(A, b, k, delay, branch, steps, residual_tol, max_iter):
    """Follow the branch-k solutions from ``delay/steps`` to ``delay``.

    Vectorized over the sets in equal steps ``h = delay/steps``. The sets
    that fail a step go on from their last solution with an adaptive step
    (:func:`_refine`). Returns ``(q, iterations)`` with NaN rows for the sets
    given up.
    """
    n_sets, n = b.shape
    q = np.full((n_sets, n), np.nan + 0j)
    iterations = np.zeros(n_sets, dtype=int)
    alive = np.arange(n_sets)
    q_prev = None
    step = delay / steps
    budget = _REFINE_BUDGET * steps
    for j in range(1, steps + 1):
        sol = solve_branch_rank_one(
            A[alive],
            b[alive],
            k[alive],
            step * j,
            branch,
            q0=q_prev,
            residual_tol=residual_tol,
            max_iter=max_iter,
            continuation_steps=0,
        )
        iterations[alive] += sol.iterations
        failed = alive[~sol.success]
        if j > 1 and failed.size and budget > 0:  # no branch-k solution to go on from before step 1
            q[failed], extra, calls = _refine(
                A[failed],
                b[failed],
                k[failed],
                step * (j - 1),
                q_prev[~sol.success],
                delay,
                branch,
                step,
                residual_tol,
                max_iter,
                budget,
            )
            iterations[failed] += extra
            budget -= calls
        q_new = np.einsum("mi,mij->mj", k[alive], sol.Q)
        alive = alive[sol.success]
        if alive.size == 0:
            return q, iterations
        q_prev = q_new[sol.success]
    q[alive] = q_prev
    return q, iterations


def _refine(A, b, k, delay_from, q_from, delay, branch, step, residual_tol, max_iter, max_calls):
    """Continuation of the sets that failed at ``delay_from + step``, from ``delay_from`` (solutions ``q_from``).

    Each set's step is halved after a failure and doubled (up to ``step``)
    after a success; a set is given up when its step falls below
    ``step·``:data:`_MIN_STEP_FRACTION` or after :data:`_MAX_REFINE_SOLVES`
    solves. The sets advance together: those aiming at the same delay are
    solved in one vectorized call, at most ``max_calls`` calls in all.
    Returns ``(q, iterations, calls)``, NaN rows for the sets given up.
    """
    m = q_from.shape[0]
    at = np.full(m, float(delay_from))
    h = np.full(m, step / 2.0)
    q = np.array(q_from, dtype=complex)
    iterations = np.zeros(m, dtype=int)
    solves = np.zeros(m, dtype=int)
    arrived = np.zeros(m, dtype=bool)
    active = np.ones(m, dtype=bool)
    calls = 0
    while active.any() and calls < max_calls:
        idx = np.flatnonzero(active)
        target = np.minimum(delay, at[idx] + h[idx])
        groups, which = np.unique(np.round(target, 12), return_inverse=True)
        for g in range(min(groups.size, max_calls - calls)):
            calls += 1
            sel = idx[which == g]
            t = float(target[which == g][0])
            sol = solve_branch_rank_one(
                A[sel],
                b[sel],
                k[sel],
                t,
                branch,
                q0=q[sel],
                residual_tol=residual_tol,
                max_iter=max_iter,
                continuation_steps=0,
            )
            iterations[sel] += sol.iterations
            solves[sel] += 1
            ok, bad = sel[sol.success], sel[~sol.success]
            at[ok] = t
            q[ok] = np.einsum("mi,mij->mj", k[ok], sol.Q[sol.success])
            h[ok] = np.minimum(step, 2.0 * h[ok])
            h[bad] /= 2.0
        arrived |= at >= delay
        active &= ~arrived & (h >= step * _MIN_STEP_FRACTION) & (solves < _MAX_REFINE_SOLVES)
    q[~arrived] = np.nan
    return q, iterations, calls


def solve_branch_rank_one(
    A: np.ndarray,
    b: np.ndarray,
    k: np.ndarray,
    delay: float,
    branch: int = 0,
    *,
    q0: np.ndarray | None = None,
    residual_tol: float = RESIDUAL_TOL,
    max_iter: int = 60,
    continuation_steps: int = 64,
) -> BranchSolution:
    """``Q_k``, ``S_k`` of ``x' = A x + b kᵀ x(t-θ)`` by the rank-one closed form.

    Parameters
    ----------
    A : numpy.ndarray
        Shape ``(M, n, n)`` or ``(n, n)``.
    b, k : numpy.ndarray
        Shape ``(M, n)`` or ``(n,)``: ``Ad = b kᵀ`` (for the ACC follower
        ``b = B``, ``k = K``).
    delay : float
        θ (s), ``>= 0``.
    branch : int
        Lambert W branch.
    q0 : numpy.ndarray, optional
        Starting ``q = Qᵀk``, shape ``(M, n)`` (then the only start). By
        default Newton starts, for the sets not yet solved, in turn from: the
        conjugate of branch ``-k``'s solution (``k < 0``, real systems); the
        commuting solution ``Q = e^{-Aθ}`` (exact when ``A`` and ``Ad``
        commute); ``Q = I``; and a continuation in the delay, solving at
        ``θ·j/continuation_steps`` for ``j = 1, 2, ...`` from the previous
        solution (a set that fails a step goes on from its last solution
        with the step halved, see :func:`_continuation`). The message of
        each set names the start that converged.
    residual_tol : float
        A set succeeds when ``‖S - A - Ad e^{-Sθ}‖_F <= residual_tol``.
    max_iter : int
        Newton iterations per start.
    continuation_steps : int
        Steps of the delay continuation (0: none).

    Returns
    -------
    BranchSolution

    Notes
    -----
    With ``H = Ad θ Q = θ b qᵀ`` (``qᵀ = kᵀQ``), ``μ = θ qᵀb`` and
    ``c = W_k(μ)/μ``: ``S = A + c b qᵀ`` and the defining equation
    ``W e^{W + Aθ} = Ad θ`` reduces to the n equations
    ``c qᵀ e^{Sθ} = kᵀ``. The branch is built in: ``trace(Sθ - Aθ) = W_k(μ)``.
    Solutions on a branch are not unique when ``A`` and ``Ad`` do not commute
    (any n distinct characteristic roots with the right sum form one); the
    one found depends on the start.
    """
    delay = require_delay(delay)
    A = _as_stack("A", A, 3).astype(float)
    b = _as_stack("b", b, 2)
    k = _as_stack("k", k, 2)
    A, b, k = np.broadcast_arrays(A, b[:, None, :], k[:, None, :])
    b, k = b[:, 0, :], k[:, 0, :]
    Ad = b[:, :, None] * k[:, None, :]
    n_sets, n = b.shape
    if delay == 0:
        return _zero_delay(A, Ad, branch)
    kk = np.einsum("mi,mi->m", k, k)
    if np.any(kk == 0):
        raise ParameterError("rank-one delay matrix needs a nonzero k (kᵀk > 0)")

    def F(q, idx):
        mu = delay * np.einsum("mi,mi->m", q, b[idx])
        c = _w_over_mu(mu, branch)
        g = c[:, None] * q
        S = A[idx] + b[idx][:, :, None] * g[:, None, :]
        return np.einsum("mi,mij->mj", g, batched_expm(delay * S)) - k[idx]

    def S_of(q):
        mu = delay * np.einsum("mi,mi->m", q, b)
        c = _w_over_mu(mu, branch)
        return A + b[:, :, None] * (c[:, None] * q)[:, None, :]

    scale = 1.0 + np.linalg.norm(k, axis=-1)
    if q0 is not None:
        starts = [np.broadcast_to(np.asarray(q0, dtype=complex), (n_sets, n))]
        names = ["given start"]
    else:
        starts = [np.einsum("mi,mij->mj", k, batched_expm(-delay * A)), k]
        names = ["commuting start Q = exp(-Aθ)", "identity start Q = I"]
    mirrored = branch < 0 and q0 is None and all(np.isrealobj(x) for x in (A, b, k))
    if mirrored:
        # Real systems: W_{-k}(z̄) = conj(W_k(z)) off the branch cut, so
        # S_{-k} = conj(S_k). A real start on branch -k sits on the cut and
        # traps Newton in real iterates; the conjugate of branch k is tried
        # first, and checked like any other start.
        mirror = solve_branch_rank_one(A, b, k, delay, -branch, residual_tol=residual_tol, max_iter=max_iter)
        mirror_q = np.einsum("mi,mij->mj", k, np.conj(mirror.Q))
        starts = [np.where(mirror.success[:, None], mirror_q, starts[0])] + starts
        names = [f"conjugate of branch {-branch}"] + names
    q = np.full((n_sets, n), np.nan + 0j)
    iterations = np.zeros(n_sets, dtype=int) if not mirrored else mirror.iterations.copy()
    used = np.array(["(none)"] * n_sets, dtype=object)
    todo = np.arange(n_sets)
    for start, name in zip(starts, names):
        z, it = _newton(lambda z, idx, todo=todo: F(z, todo[idx]), start[todo], scale[todo], max_iter)
        q[todo] = z
        iterations[todo] += it
        used[todo] = name
        with np.errstate(invalid="ignore", over="ignore"):
            res = lambertw_residual(S_of(q)[todo], A[todo], Ad[todo], delay)
        todo = todo[~(res <= residual_tol)]
        if todo.size == 0:
            break
    if todo.size and q0 is None and continuation_steps > 0:
        q_c, it_c = _continuation(
            A[todo], b[todo], k[todo], delay, branch, continuation_steps, residual_tol, max_iter
        )
        iterations[todo] += it_c
        ok = np.isfinite(q_c).all(axis=-1)
        q[todo[ok]] = q_c[ok]
        used[todo[ok]] = f"continuation in θ ({continuation_steps} steps)"
    with np.errstate(invalid="ignore", over="ignore"):
        S = S_of(q)
    Q = k[:, :, None] * q[:, None, :] / kk[:, None, None]
    return _finish(branch, delay, A, Ad, S, Q, iterations, residual_tol, "rank-one", starts_used=used)


def _solve_full_rank(A, Ad, delay, branch, Q0, residual_tol, max_iter) -> BranchSolution:
    n_sets, n, _ = A.shape
    if delay == 0:
        return _zero_delay(A, Ad, branch)

    def W_of(Qflat, idx):
        H = delay * Ad[idx] @ Qflat.reshape(-1, n, n)
        W, _ = _matrix_lambertw(H, branch)
        return W

    def F(Qflat, idx):
        W = W_of(Qflat, idx)
        out = W @ batched_expm(W + delay * A[idx]) - delay * Ad[idx]
        return out.reshape(len(idx), n * n) / delay

    scale = 1.0 + np.linalg.norm(Ad, axis=(-2, -1))
    if Q0 is not None:
        starts = [np.broadcast_to(np.asarray(Q0, dtype=complex), (n_sets, n, n))]
    else:
        starts = [batched_expm(-delay * A).astype(complex), np.broadcast_to(np.eye(n) + 0j, (n_sets, n, n))]
    if branch < 0 and Q0 is None:
        # Real systems: S_{-k} = conj(S_k) (see solve_branch_rank_one).
        mirror = _solve_full_rank(A, Ad, delay, -branch, None, residual_tol, max_iter)
        starts = [np.where(mirror.success[:, None, None], np.conj(mirror.Q), starts[0])] + starts
    Q = np.full((n_sets, n, n), np.nan + 0j)
    iterations = np.zeros(n_sets, dtype=int) if not (branch < 0 and Q0 is None) else mirror.iterations.copy()
    todo = np.arange(n_sets)
    all_idx = np.arange(n_sets)
    for start in starts:
        z, it = _newton(
            lambda z, idx, todo=todo: F(z, todo[idx]), start[todo].reshape(-1, n * n), scale[todo], max_iter
        )
        Q[todo] = z.reshape(-1, n, n)
        iterations[todo] += it
        with np.errstate(invalid="ignore", over="ignore"):
            S_t = A[todo] + W_of(Q[todo].reshape(-1, n * n), todo) / delay
            res = lambertw_residual(S_t, A[todo], Ad[todo], delay)
        todo = todo[~(res <= residual_tol)]
        if todo.size == 0:
            break
    with np.errstate(invalid="ignore", over="ignore"):
        S = A + W_of(Q.reshape(-1, n * n), all_idx) / delay
    return _finish(branch, delay, A, Ad, S, Q, iterations, residual_tol, "eigendecomposition")


def solve_branch(
    A: np.ndarray,
    Ad: np.ndarray,
    delay: float,
    branch: int = 0,
    *,
    Q0: np.ndarray | None = None,
    residual_tol: float = RESIDUAL_TOL,
    max_iter: int = 60,
    rank_tol: float = 1e-12,
) -> BranchSolution:
    """``Q_k`` and ``S_k`` of ``x'(t) = A x(t) + Ad x(t - θ)`` for M systems.

    Parameters
    ----------
    A, Ad : numpy.ndarray
        Shape ``(M, n, n)`` or ``(n, n)``.
    delay : float
        θ (s), ``>= 0``. At θ = 0 the principal branch is ``S_0 = A + Ad``
        and no other branch exists.
    branch : int
        Lambert W branch k.
    Q0 : numpy.ndarray, optional
        Newton start for ``Q`` (full-rank path only), shape ``(M, n, n)``;
        default: ``e^{-Aθ}``, then ``I``.
    residual_tol : float
        Success bound on ``‖S - A - Ad e^{-Sθ}‖_F``.
    max_iter : int
        Newton iterations per start.
    rank_tol : float
        A singular value below ``rank_tol·σ_max`` counts as zero.

    Returns
    -------
    BranchSolution
        Rank-one ``Ad`` goes through :func:`solve_branch_rank_one`, full-rank
        ``Ad`` through the eigendecomposition; a set of any other rank fails
        with that message.

    Examples
    --------
    Asl & Ulsoy (2003), Example 1: the principal branch holds the rightmost roots.

    >>> import numpy as np
    >>> A = np.array([[-1.0, -3.0], [2.0, -5.0]])
    >>> Ad = np.array([[1.66, -0.697], [0.93, -0.330]])
    >>> sol = solve_branch(A, Ad, 1.0, 0).raise_if_failed()
    >>> np.round(sol.eigenvalues[0].real, 4).tolist()
    [-1.0119, -1.9841]
    """
    delay = require_delay(delay)
    A = _as_stack("A", A, 3).astype(float)
    Ad = _as_stack("Ad", Ad, 3).astype(float)
    A, Ad = np.broadcast_arrays(A, Ad)
    n_sets, n, _ = A.shape
    sv = np.linalg.svd(Ad, compute_uv=False)
    rank = (sv > rank_tol * np.maximum(sv[:, :1], 1e-300)).sum(axis=-1)
    rank[sv[:, 0] == 0] = 0
    groups = {}
    full = np.flatnonzero(rank == n)
    one = np.flatnonzero((rank == 1) & (n > 1))
    if full.size:
        groups["eigendecomposition"] = (
            full,
            _solve_full_rank(A[full], Ad[full], delay, branch, Q0, residual_tol, max_iter),
        )
    if one.size:
        U, s, Vh = np.linalg.svd(Ad[one])
        b = U[:, :, 0] * s[:, :1]
        k = Vh[:, 0, :]
        groups["rank-one"] = (
            one,
            solve_branch_rank_one(A[one], b, k, delay, branch, residual_tol=residual_tol, max_iter=max_iter),
        )
    if len(groups) == 1 and sum(len(g[0]) for g in groups.values()) == n_sets:
        return next(iter(groups.values()))[1]
    return _merge(groups, rank, A, branch, delay)


def _merge(groups, rank, A, branch, delay) -> BranchSolution:
    n_sets, n, _ = A.shape
    nan = np.nan + 0j
    S = np.full((n_sets, n, n), nan)
    Q = np.full((n_sets, n, n), nan)
    eig = np.full((n_sets, n), nan)
    residual = np.full(n_sets, np.inf)
    success = np.zeros(n_sets, dtype=bool)
    iterations = np.zeros(n_sets, dtype=int)
    messages = [f"delay matrix has rank {int(r)}: only rank one and full rank are supported" for r in rank]
    for idx, sol in groups.values():
        S[idx], Q[idx], eig[idx] = sol.S, sol.Q, sol.eigenvalues
        residual[idx], success[idx], iterations[idx] = sol.residual, sol.success, sol.iterations
        for j, i in enumerate(idx):
            messages[i] = sol.message[j]
    return BranchSolution(
        branch=int(branch),
        delay=float(delay),
        S=S,
        Q=Q,
        eigenvalues=eig,
        residual=residual,
        success=success,
        iterations=iterations,
        message=tuple(messages),
        method="mixed",
    )
