"""A straight multi-lane highway network, built with ``netconvert`` and cached by content.

The network is one edge ``highway`` from node ``start`` at x = 0 to node
``end`` at x = ``length``, with ``lanes`` lanes (index 0 is the rightmost) of
equal width and one speed limit. All lanes of a straight edge have the same
length, so lane positions of vehicles in different lanes are directly
comparable.

``netconvert`` comes from the ``eclipse-sumo`` wheel (``sumo.SUMO_HOME``); no
system SUMO is assumed. Networks are cached in a user cache directory under a
name made from a hash of everything that determines the file (the node and
edge definitions, the netconvert options and the SUMO version), so equal
requests reuse one file and concurrent processes never see a half-written
one (the file is written under a temporary name and renamed). Other
networks (e.g. the parallel roads of :mod:`runner.sumo.packed`) are built and
cached the same way with :func:`build_cached_network`.
"""

from __future__ import annotations

import functools
import hashlib
import logging
import os
import re
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

from acc_controller.validation import ParameterError, require_positive

__all__ = [
    "HighwaySpec",
    "EDGE_ID",
    "highway_network",
    "build_cached_network",
    "cache_directory",
    "sumo_binary",
    "sumo_version",
    "NetworkBuildError",
]

logger = logging.getLogger(__name__)

#: Id of the one edge of the highway.
EDGE_ID = "highway"

#: Environment variable that overrides the cache directory.
CACHE_ENV = "CUTIN_ACC_CACHE"


#: What a network name (the prefix of its cached file name) may contain.
_NAME = re.compile(r"[A-Za-z0-9_-]+")

#: Networks this process already has: (spec, folder) -> path.
_BUILT: dict[tuple[HighwaySpec, Path], Path] = {}


class NetworkBuildError(RuntimeError):
    """``netconvert`` failed or could not be found."""


@dataclass(frozen=True)
class HighwaySpec:
    """A straight highway.

    Parameters
    ----------
    length : float
        Length of the road (m), ``> 0``.
    lanes : int
        Number of lanes, ``>= 1``.
    speed_limit : float
        Speed limit of every lane (m/s), ``> 0``.
    lane_width : float
        Width of every lane (m), ``> 0``; SUMO's default is 3.2 m.
    """

    length: float = 2000.0
    lanes: int = 2
    speed_limit: float = 50.0
    lane_width: float = 3.2

    def __post_init__(self) -> None:
        object.__setattr__(self, "length", require_positive("length", self.length, "m"))
        if isinstance(self.lanes, bool) or not isinstance(self.lanes, int) or not self.lanes >= 1:
            raise ParameterError(f"lanes must be an integer >= 1, got {self.lanes!r}")
        object.__setattr__(self, "speed_limit", require_positive("speed_limit", self.speed_limit, "m/s"))
        object.__setattr__(self, "lane_width", require_positive("lane_width", self.lane_width, "m"))

    def nodes_xml(self) -> str:
        """The plain-XML node file for netconvert."""
        return (
            "<nodes>\n"
            '    <node id="start" x="0.00" y="0.00" type="priority"/>\n'
            f'    <node id="end" x="{self.length:.2f}" y="0.00" type="priority"/>\n'
            "</nodes>\n"
        )

    def edges_xml(self) -> str:
        """The plain-XML edge file for netconvert."""
        return (
            "<edges>\n"
            f'    <edge id="{EDGE_ID}" from="start" to="end" numLanes="{self.lanes}" '
            f'speed="{self.speed_limit:.4f}" width="{self.lane_width:.4f}" spreadType="right"/>\n'
            "</edges>\n"
        )


_NETCONVERT_OPTIONS = (
    "--no-turnarounds",
    "true",
    "--offset.disable-normalization",
    "true",
    "--no-warnings",
    "true",
)


def sumo_binary(name: str) -> Path:
    """Path of a SUMO executable (``sumo``, ``netconvert``, ``sumo-gui``) from the eclipse-sumo wheel."""
    try:
        import sumo
    except ImportError as exc:  # pragma: no cover - a dependency
        raise NetworkBuildError(
            "the eclipse-sumo package is not installed (pip install eclipse-sumo)"
        ) from exc
    path = Path(sumo.SUMO_HOME) / "bin" / name
    if os.name == "nt":  # pragma: no cover
        path = path.with_suffix(".exe")
    if not path.exists():
        raise NetworkBuildError(f"{name} not found at {path} (eclipse-sumo wheel incomplete?)")
    return path


@functools.lru_cache(maxsize=1)
def sumo_version() -> str:
    """Version of the eclipse-sumo wheel (e.g. ``"1.28.0"``)."""
    from importlib.metadata import version

    return version("eclipse-sumo")


def cache_directory() -> Path:
    """Where networks are cached.

    ``$CUTIN_ACC_CACHE`` if set, else ``$XDG_CACHE_HOME/cutin-acc``, else
    ``~/.cache/cutin-acc``.
    """
    override = os.environ.get(CACHE_ENV)
    if override:
        return Path(override)
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "cutin-acc"


def highway_network(spec: HighwaySpec = HighwaySpec(), cache_dir: Path | str | None = None) -> Path:
    """The ``.net.xml`` file of a straight highway, built once and cached.

    Parameters
    ----------
    spec : HighwaySpec
        Length, lanes, speed limit and lane width.
    cache_dir : path, optional
        Cache directory; default :func:`cache_directory`.

    Returns
    -------
    pathlib.Path
        The network file (``highway-<hash>.net.xml``).

    Raises
    ------
    NetworkBuildError
        If netconvert fails (its messages are included).
    """
    if not isinstance(spec, HighwaySpec):
        raise ParameterError(f"spec must be a HighwaySpec, got {spec!r}")
    folder = Path(cache_dir) if cache_dir is not None else cache_directory()
    known = _BUILT.get((spec, folder))
    if known is not None and known.exists():
        return known
    target = build_cached_network("highway", spec.nodes_xml(), spec.edges_xml(), folder)
    _BUILT[(spec, folder)] = target
    return target


def build_cached_network(
    name: str, nodes_xml: str, edges_xml: str, cache_dir: Path | str | None = None
) -> Path:
    """Build a ``.net.xml`` file from plain-XML nodes and edges with netconvert, cached by content.

    The file is ``<name>-<hash>.net.xml`` in the cache directory, where the
    hash covers the SUMO version, both XML texts and the netconvert options:
    equal requests reuse one file. A new network is built in a temporary
    directory inside the cache and renamed into place, so concurrent
    processes never see a half-written file.

    Parameters
    ----------
    name : str
        Prefix of the file name (letters, digits, ``-`` and ``_``), e.g. ``"highway"``.
    nodes_xml, edges_xml : str
        netconvert's plain-XML node file (``<nodes>...</nodes>``) and edge file (``<edges>...</edges>``).
    cache_dir : path, optional
        Cache directory; default :func:`cache_directory`.

    Returns
    -------
    pathlib.Path
        The network file.

    Raises
    ------
    ParameterError
        If ``name`` is not a plain file-name prefix.
    NetworkBuildError
        If netconvert fails (its messages are included).
    """
    if not isinstance(name, str) or not _NAME.fullmatch(name):
        raise ParameterError(f"network name must be letters, digits, '-' or '_', got {name!r}")
    folder = Path(cache_dir) if cache_dir is not None else cache_directory()
    key = hashlib.sha256(
        "\n".join([sumo_version(), nodes_xml, edges_xml, " ".join(_NETCONVERT_OPTIONS)]).encode()
    ).hexdigest()[:16]
    target = folder / f"{name}-{key}.net.xml"
    if target.exists():
        return target
    folder.mkdir(parents=True, exist_ok=True)
    with tempfile.TemporaryDirectory(dir=folder, prefix=".build-") as tmp:
        tmp_path = Path(tmp)
        nodes, edges, out = (tmp_path / f"{name}.{ext}.xml" for ext in ("nod", "edg", "net"))
        nodes.write_text(nodes_xml)
        edges.write_text(edges_xml)
        cmd = [
            str(sumo_binary("netconvert")),
            "--node-files", str(nodes),
            "--edge-files", str(edges),
            "--output-file", str(out),
            *_NETCONVERT_OPTIONS,
        ]  # fmt: skip
        result = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if result.returncode != 0 or not out.exists():
            message = (result.stderr or result.stdout).strip().replace("\n", " | ")
            raise NetworkBuildError(f"netconvert failed ({result.returncode}): {message}")
        os.replace(out, target)
    logger.info("built network %s", target)
    return target
