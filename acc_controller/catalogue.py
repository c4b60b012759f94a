"""A catalogue of controller parameter sets, held as arrays.

The catalogue is the distribution over which the stochastic safety measures
are taken: one row per calibrated (or sampled) parameter set. File reading
lives in :mod:`sumo_scenarios.files`; this module only validates arrays.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass

import numpy as np

from acc_controller.parameters import ControllerParams
from acc_controller.validation import ParameterError

__all__ = [
    "CATALOGUE_COLUMNS",
    "ParameterCatalogue",
    "characteristic_coefficients_no_delay",
    "stable_without_delay",
]

#: Column order of the catalogue CSV.
CATALOGUE_COLUMNS = ("ks", "kv", "ka", "lag", "time_gap", "standstill")


def _set_name(index: int) -> str:
    """How an error names set ``index``: counted from 0 as everywhere in the package, and as a data row."""
    return f"set {index} (data row {index + 1})"


@dataclass(frozen=True)
class ParameterCatalogue:
    """M controller parameter sets as arrays of shape ``(M,)``.

    Attributes
    ----------
    ks, kv, ka, lag, time_gap, standstill : numpy.ndarray
        Shape ``(M,)`` each; units as in :class:`ControllerParams`.
    """

    ks: np.ndarray
    kv: np.ndarray
    ka: np.ndarray
    lag: np.ndarray
    time_gap: np.ndarray
    standstill: np.ndarray

    def __post_init__(self) -> None:
        arrays = {}
        for name in CATALOGUE_COLUMNS:
            value = np.atleast_1d(np.asarray(getattr(self, name), dtype=float))
            if value.ndim != 1:
                raise ParameterError(f"catalogue column {name} must be 1-D, got shape {value.shape}")
            arrays[name] = value
        sizes = {a.shape[0] for a in arrays.values()}
        if len(sizes) != 1:
            raise ParameterError(f"catalogue columns differ in length: {sorted(sizes)}")
        (size,) = sizes
        if size == 0:
            raise ParameterError("catalogue has no parameter sets")
        for name, value in arrays.items():
            bad = np.flatnonzero(~np.isfinite(value))
            if bad.size:
                raise ParameterError(
                    f"catalogue column {name} must be finite, got {float(value[bad[0]])!r} in {_set_name(bad[0])}"
                )
            value.setflags(write=False)
            object.__setattr__(self, name, value)
        for name, low in (("lag", 0.0),):
            bad = np.flatnonzero(~(arrays[name] > low))
            if bad.size:
                raise ParameterError(
                    f"catalogue column {name} must be > {low}, got {float(arrays[name][bad[0]])!r} in {_set_name(bad[0])}"
                )
        for name in ("time_gap", "standstill"):
            bad = np.flatnonzero(~(arrays[name] >= 0))
            if bad.size:
                raise ParameterError(
                    f"catalogue column {name} must be >= 0, got {float(arrays[name][bad[0]])!r} in {_set_name(bad[0])}"
                )

    def __len__(self) -> int:
        return int(self.ks.shape[0])

    @classmethod
    def from_columns(cls, columns: Mapping[str, object]) -> ParameterCatalogue:
        """Build from a mapping with exactly the keys of :data:`CATALOGUE_COLUMNS`."""
        missing = [c for c in CATALOGUE_COLUMNS if c not in columns]
        extra = [c for c in columns if c not in CATALOGUE_COLUMNS]
        if missing:
            raise ParameterError(f"catalogue is missing column(s) {', '.join(missing)}")
        if extra:
            raise ParameterError(
                f"catalogue has unknown column(s) {', '.join(extra)}; expected {', '.join(CATALOGUE_COLUMNS)}"
            )
        return cls(**{c: columns[c] for c in CATALOGUE_COLUMNS})

    @classmethod
    def from_params(cls, params: ControllerParams | list[ControllerParams]) -> ParameterCatalogue:
        """A catalogue of one or several :class:`ControllerParams`."""
        if isinstance(params, ControllerParams):
            params = [params]
        return cls(**{c: [getattr(p, c) for p in params] for c in CATALOGUE_COLUMNS})

    def params(self, index: int) -> ControllerParams:
        """Set ``index`` as a :class:`ControllerParams`."""
        return ControllerParams(**{c: float(getattr(self, c)[index]) for c in CATALOGUE_COLUMNS})

    def subset(self, index: np.ndarray | slice) -> ParameterCatalogue:
        """The sets selected by ``index`` (an index array, mask or slice)."""
        return ParameterCatalogue(**{c: getattr(self, c)[index] for c in CATALOGUE_COLUMNS})

    def as_columns(self) -> dict[str, np.ndarray]:
        """The columns as a dict of arrays, in :data:`CATALOGUE_COLUMNS` order."""
        return {c: np.array(getattr(self, c)) for c in CATALOGUE_COLUMNS}


def characteristic_coefficients_no_delay(catalogue: ParameterCatalogue) -> np.ndarray:
    """Coefficients of the θ = 0 characteristic polynomial, highest power first.

    With θ = 0 the quasi-polynomial ``T_L s³ + s² - e^{-sθ}(ka s² - (kv + τ ks) s - ks)``
    becomes ``T_L s³ + (1 - ka) s² + (kv + τ ks) s + ks``.

    Returns
    -------
    numpy.ndarray
        Shape ``(M, 4)``.
    """
    c = catalogue
    return np.stack([c.lag, 1.0 - c.ka, c.kv + c.time_gap * c.ks, c.ks], axis=-1)


def stable_without_delay(catalogue: ParameterCatalogue) -> np.ndarray:
    """Asymptotic stability of each set at θ = 0, by the Routh-Hurwitz criterion.

    A cubic ``a3 s³ + a2 s² + a1 s + a0`` with ``a3 > 0`` has all roots in the
    open left half plane iff ``a2, a1, a0 > 0`` and ``a2·a1 > a3·a0``.

    Returns
    -------
    numpy.ndarray
        Boolean, shape ``(M,)``.
    """
    a3, a2, a1, a0 = characteristic_coefficients_no_delay(catalogue).T
    return (a3 > 0) & (a2 > 0) & (a1 > 0) & (a0 > 0) & (a2 * a1 > a3 * a0)
