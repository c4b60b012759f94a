"""Which vehicles the ACC drives: by vType or vClass, a seeded share of them, and their parameter sets.

A vehicle's draw depends only on the seed and its id (a hash, not the order in
which vehicles depart nor Python's salted ``hash``), so the same seed gives
the same controlled vehicles and the same catalogue sets in every run of a
configuration, also when penetration or the catalogue changes the traffic.
"""

from __future__ import annotations

import gzip
import hashlib
import xml.etree.ElementTree as ET
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any

from acc_controller.validation import ParameterError

__all__ = ["FleetSelection", "uniform_draw", "vtypes_in_routes"]

_SCALE = float(2**64)


def uniform_draw(seed: int, vehicle_id: str, purpose: str) -> float:
    """A number in ``[0, 1)`` fixed by ``(seed, vehicle_id, purpose)``.

    Examples
    --------
    >>> from runner.sumo.fleet import uniform_draw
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


#: SUMO's vType of a vehicle without a ``type`` attribute.
DEFAULT_VTYPE = "DEFAULT_VEHTYPE"
_VEHICLE_TAGS = frozenset(("vehicle", "flow", "trip"))


def vtypes_in_routes(files: Iterable[str]) -> tuple[set[str], set[str], dict[str, set[str]]] | None:
    """The vTypes the vehicles of some SUMO route (or additional) files use, those the files define,
    and their ``vTypeDistribution`` members.

    A vehicle, flow or trip uses its ``type`` (``DEFAULT_VEHTYPE`` without
    one); a ``vTypeDistribution`` it uses lends every member (nested vTypes
    and its ``vTypes`` list). Plain and gzipped XML are read.

    Returns
    -------
    (used, defined, distributions) : tuple, or None
        Sets of vType ids and a dict from each distribution id to its member
        ids; ``None`` when a file cannot be read or parsed (then nothing is known).

    Examples
    --------
    >>> import tempfile, pathlib
    >>> from runner.sumo.fleet import vtypes_in_routes
    >>> path = pathlib.Path(tempfile.mkdtemp()) / "r.rou.xml"
    >>> _ = path.write_text('<routes><vType id="car"/><vType id="bus"/>'
    ...                     '<flow id="f" type="car" route="r" begin="0" end="9" number="3"/></routes>')
    >>> used, defined, distributions = vtypes_in_routes([str(path)])
    >>> sorted(used), sorted(defined)
    (['car'], ['bus', 'car'])
    """
    used: set[str] = set()
    defined: set[str] = set()
    members: dict[str, set[str]] = {}
    for name in files:
        try:
            opener = gzip.open if name.endswith(".gz") else open
            with opener(name, "rb") as stream:
                root = ET.parse(stream).getroot()
        except (OSError, ET.ParseError, EOFError):
            return None
        for element in root.iter():
            tag = element.tag
            if tag in _VEHICLE_TAGS:
                used.add(element.get("type", DEFAULT_VTYPE))
            elif tag == "vType":
                defined.add(element.get("id", ""))
            elif tag == "vTypeDistribution":
                ids = set((element.get("vTypes") or "").split())
                ids |= {child.get("id", "") for child in element.iter("vType")}
                members[element.get("id", "")] = ids
                defined.add(element.get("id", ""))
    pending = list(used)
    while pending:
        for member in members.get(pending.pop(), ()):
            if member not in used:
                used.add(member)
                pending.append(member)
    return used, defined, members
