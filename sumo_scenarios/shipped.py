"""SUMO's own shipped scenarios (``tools/game`` of the eclipse-sumo wheel), and configurations around them.

The wheel ships playable demo scenarios that nobody in this project wrote: ``ramp.sumocfg`` (a
motorway with on- and off-ramps), ``fkk_in.sumocfg`` (Ingolstadt, traffic lights) and the files of
a Bremen motorway with an on-ramp under ``highway/`` whose own configuration is disabled.
:func:`shipped_highway_config` writes a configuration around those files.
"""

from __future__ import annotations

import math
from pathlib import Path

import sumo

from acc_controller.validation import ParameterError

__all__ = ["GAME_DIR", "shipped_highway_config"]

#: The wheel's ``tools/game`` folder.
GAME_DIR = Path(sumo.SUMO_HOME) / "tools" / "game"


def shipped_highway_config(folder: Path | str, *, end: float = 300.0) -> Path:
    """Write ``highway.sumocfg`` around the wheel's ``highway/`` network and routes; returns its path.

    The routes offer 7,500 vehicles/h on the motorway and 600 vehicles/h on the on-ramp
    (``highway/highway.rou.xml``); with SUMO's own drivers about 2,400 vehicles arrive in 20
    simulated minutes at step 0.1 s.

    Parameters
    ----------
    folder : path
        Where the configuration goes (created if needed).
    end : float
        The configuration's end time (s, finite and ``> 0``).

    Returns
    -------
    Path
        The configuration, ``folder / "highway.sumocfg"``.

    Raises
    ------
    ParameterError
        If ``end`` is not a finite time above 0 (nothing is written).
    """
    if not (isinstance(end, (int, float)) and math.isfinite(end) and end > 0):
        raise ParameterError(f"end must be a finite time > 0 s, got {end!r}")
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    config = folder / "highway.sumocfg"
    files = GAME_DIR / "highway"
    config.write_text(
        "<configuration>\n"
        f'  <input><net-file value="{files / "highway.net.xml"}"/>'
        f'<route-files value="{files / "highway.rou.xml"}"/></input>\n'
        f'  <time><end value="{float(end)!r}"/></time>\n'
        "</configuration>\n",
        encoding="utf-8",
    )
    return config
