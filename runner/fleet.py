"""Which vehicles the ACC drives: by vType or vClass, a seeded share of them, and their parameter sets.

A vehicle's draw depends only on the seed and its id (a hash, not the order in
which vehicles depart nor Python's salted ``hash``), so the same seed gives
the same controlled vehicles and the same catalogue sets in every run of a
configuration, also when penetration or the catalogue changes the traffic.
"""

from __future__ import annotations

import hashlib
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

from acc_controller.validation import ParameterError

__all__ = ["FleetSelection", "uniform_draw"]

_SCALE = float(2**64)


def uniform_draw(seed: int, vehicle_id: str, purpose: str) -> float:
    """A number in ``[0, 1)`` fixed by ``(seed, vehicle_id, purpose)``.

    Examples
    --------
    >>> from runner.fleet import uniform_draw
    >>> uniform_draw(1, "car.3", "penetration") == uniform_draw(1, "car.3", "penetration")
    True
    >>> uniform_draw(1, "car.3", "penetration") == uniform_draw(2, "car.3", "penetration")
    False
    """
    digest = hashlib.blake2b(f"{seed}\x00{purpose}\x00{vehicle_id}".encode(), digest_size=8).digest()
    return int.from_bytes(digest, "little") / _SCALE


@dataclass(frozen=True)
class FleetSelection:
    """The vehicles of some vTypes or vClasses, a seeded share of them.

    Parameters
    ----------
    vtypes, vclasses : tuple of str
        Candidates: vehicles of these vTypes or these vClasses (either).
    penetration : float
        Share in ``[0, 1]`` of the candidates that are chosen.
    seed : int
        Seed of the draws (``>= 0``).
    """

    vtypes: tuple[str, ...] = ()
    vclasses: tuple[str, ...] = ()
    penetration: float = 1.0
    seed: int = 0

    def __post_init__(self) -> None:
        p = self.penetration
        if isinstance(p, bool) or not isinstance(p, (int, float)) or not 0.0 <= p <= 1.0:
            raise ParameterError(f"penetration must be a share in [0, 1], got {p!r}")
        if isinstance(self.seed, bool) or not isinstance(self.seed, int) or self.seed < 0:
            raise ParameterError(f"seed must be an integer >= 0, got {self.seed!r}")

    @property
    def by_kind(self) -> bool:
        """Whether any vType or vClass is selected."""
        return bool(self.vtypes or self.vclasses)

    def chosen(self, vehicle_id: str) -> bool:
        """Whether a candidate vehicle is in the seeded share."""
        if self.penetration >= 1.0:
            return True
        return uniform_draw(self.seed, vehicle_id, "penetration") < self.penetration

    def choose(self, vehicle_ids: Sequence[str], vehicle: Any) -> list[str]:
        """The chosen ones among ``vehicle_ids`` (in the network), asking SUMO's ``vehicle`` domain their kind."""
        types, classes = set(self.vtypes), set(self.vclasses)
        out = []
        for v in vehicle_ids:
            if (types and vehicle.getTypeID(v) in types) or (
                classes and vehicle.getVehicleClass(v) in classes
            ):
                if self.chosen(v):
                    out.append(v)
        return out

    def set_index(self, vehicle_id: str, n_sets: int) -> int:
        """The catalogue set (``0 <= index < n_sets``) a vehicle gets, by a seeded draw."""
        return min(int(uniform_draw(self.seed, vehicle_id, "parameter set") * n_sets), n_sets - 1)
