"""SUMO's own ACC model on the vehicles the plugin would drive: the baseline of ``plug --baseline``.

SUMO cannot change a vehicle's car-following model at run time, so each vType
of the configuration gets a twin ``cutinacc_native__<id>`` with
``carFollowModel="ACC"`` (its other attributes copied, ``tau`` set to the
ACC's time gap), written to an additional file that is loaded beside the
configuration's own; a chosen vehicle is switched to its type's twin when it
departs (``vehicle.setType``). SUMO's ACC keeps its own fixed gains, has no
actuation lag and no sensing delay: it is the performance and traffic
baseline, not a substitute for the plugin.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path
from xml.sax.saxutils import quoteattr

from runner.sumo.session import Session

__all__ = ["TWIN_PREFIX", "native_acc_inputs", "config_additional_files"]

#: Prefix of the ACC twins' vType ids.
TWIN_PREFIX = "cutinacc_native__"

#: vType attributes copied to the twin: (XML attribute, libsumo vehicletype getter).
_COPIED = (
    ("length", "getLength"),
    ("minGap", "getMinGap"),
    ("maxSpeed", "getMaxSpeed"),
    ("accel", "getAccel"),
    ("decel", "getDecel"),
    ("emergencyDecel", "getEmergencyDecel"),
    ("apparentDecel", "getApparentDecel"),
    ("speedFactor", "getSpeedFactor"),
    ("speedDev", "getSpeedDeviation"),
    ("width", "getWidth"),
    ("vClass", "getVehicleClass"),
    ("laneChangeModel", None),
)


def config_additional_files(config: Path, option: str = "additional-files") -> list[str]:
    """The configuration's own ``additional-files`` (or another file-list ``option``), as absolute paths."""
    root = ET.parse(config).getroot()
    files: list[str] = []
    for element in root.iter(option):
        for name in (element.get("value") or "").split(","):
            name = name.strip()
            if name:
                path = Path(name)
                files.append(str(path if path.is_absolute() else (config.parent / path).resolve()))
    return files


def native_acc_inputs(config: Path, args: list[str], time_gap: float, folder: Path) -> list[str]:
    """Write the ACC twins of every vType of ``config`` into ``folder``; returns SUMO's extra arguments.

    Parameters
    ----------
    config : path
        The configuration.
    args : list of str
        The arguments the run starts SUMO with (``-c config ...``), for the probe that reads the vTypes.
    time_gap : float
        ``tau`` (s) of the twins: the ACC's desired time gap.
    folder : path
        Where ``native_acc.add.xml`` goes.
    """
    with Session(args) as session:
        vtype = session.conn.vehicletype
        lines = []
        for type_id in vtype.getIDList():
            if type_id.startswith(TWIN_PREFIX):
                continue
            attrs = {"id": TWIN_PREFIX + type_id, "carFollowModel": "ACC", "tau": repr(float(time_gap))}
            for name, getter in _COPIED:
                if getter is None:
                    continue
                value = getattr(vtype, getter)(type_id)
                attrs[name] = value if isinstance(value, str) else repr(float(value))
            lines.append(
                "    <vType " + " ".join(f"{k}={quoteattr(str(v))}" for k, v in attrs.items()) + "/>"
            )
    folder.mkdir(parents=True, exist_ok=True)
    path = folder / "native_acc.add.xml"
    path.write_text("<additional>\n" + "\n".join(lines) + "\n</additional>\n", encoding="utf-8")
    return ["--additional-files", ",".join([*config_additional_files(config), str(path)])]
