"""The network ACC in SUMO amplifies a leader's speed wave as the string-stability analysis says.

A platoon of five controlled vehicles behind a leader whose speed SUMO is told to oscillate
(20 + 0.2·sin(ω t) m/s) on a straight 16 km road with no junction in reach: the network profile's
road handling, bounds and set speed stay out of the way, so each follower's speed amplitude must
grow by ``|G(jω)|`` of :mod:`analysis.spectrum.string_stability` (a frequency-domain formula;
the SUMO run is the time-domain second method).
"""

from __future__ import annotations

import math

import numpy as np
import pytest

from acc_controller.network_profile import NetworkProfile
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams
from analysis.spectrum.string_stability import string_stability
from runner.sumo.plugin import AccPlugin
from runner.sumo.session import Session
from sumo_scenarios.network import HighwaySpec, highway_network

N_FOLLOWERS = 5
SPEED = 20.0
WAVE = 0.2  # m/s
STEP = 0.05  # s (θ = 0.3 s is six steps)
DURATION = 700.0  # s: the start has died out long before the last 8 periods (slowest root -0.23 1/s)


def _platoon_args(folder) -> list[str]:
    net = highway_network(HighwaySpec(length=16000.0, lanes=1, speed_limit=40.0))
    spacing = EXAMPLE_CONTROLLER.standstill + EXAMPLE_CONTROLLER.time_gap * SPEED  # front to front
    lines = [
        "<routes>",
        '  <vType id="acc" length="5" minGap="2.5" sigma="0" speedDev="0" maxSpeed="50"/>',
        '  <vType id="lead" length="5" minGap="2.5" sigma="0" speedDev="0" maxSpeed="50"/>',
        '  <route id="r" edges="highway"/>',
        f'  <vehicle id="lead" type="lead" route="r" depart="0" departPos="{200 + spacing * N_FOLLOWERS:.3f}" '
        f'departSpeed="{SPEED}"/>',
    ]
    for i in range(N_FOLLOWERS):
        position = 200 + spacing * (N_FOLLOWERS - 1 - i)
        lines.append(
            f'  <vehicle id="f{i}" type="acc" route="r" depart="0" departPos="{position:.3f}" '
            f'departSpeed="{SPEED}"/>'
        )
    lines.append("</routes>")
    routes = folder / "platoon.rou.xml"
    routes.write_text("\n".join(lines) + "\n")
    return ["-n", str(net), "-r", str(routes), "--step-length", str(STEP), "--no-step-log", "true",
            "--no-warnings", "true"]  # fmt: skip


def test_the_network_acc_in_sumo_grows_a_speed_wave_by_the_peak_gain(tmp_path):
    delay = 0.3
    analysis = string_stability(EXAMPLE_CONTROLLER, delay)
    omega = analysis.peak_frequency
    n_steps = int(round(DURATION / STEP))
    window = int(round(8 * 2 * math.pi / omega / STEP))
    speeds = np.empty((window, N_FOLLOWERS + 1))
    order = ["lead", *(f"f{i}" for i in range(N_FOLLOWERS))]
    with Session(_platoon_args(tmp_path)) as session:
        conn = session.conn
        plugin = AccPlugin(
            conn,
            EXAMPLE_CONTROLLER,
            SensingParams(delay=delay),
            ResponseParams(),
            vtypes=["acc"],
            profile=NetworkProfile(reference_length=5.0),
        )
        conn.simulationStep()
        conn.vehicle.setSpeedMode("lead", 0)  # the wave exactly as told
        plugin.step()
        for k in range(n_steps):
            t = float(conn.simulation.getTime())
            conn.vehicle.setSpeed("lead", SPEED + WAVE * math.sin(omega * t))
            conn.simulationStep()
            plugin.step()
            if k >= n_steps - window:
                speeds[k - (n_steps - window)] = [conn.vehicle.getSpeed(v) for v in order]
        counts = plugin.road.counts
        assert counts.zone_vehicle_steps == 0 and counts.acc_share == 1.0  # the road stayed out of it
    t = np.arange(window) * STEP
    amplitude = np.abs((speeds - speeds.mean(axis=0)).T @ np.exp(-1j * omega * t)) * 2 / window
    ratios = amplitude[1:] / amplitude[:-1]
    # SUMO moves vehicles by the Euler update x += v_new·h, first order in h: measured 1.1633 per
    # vehicle against the continuous model's 1.1663 (-0.27 %); the project's discrete controller
    # with the same update in numpy gives 1.1633 as well. The tolerance (0.5 %) still tells the
    # model apart from one with ka on the undelayed acceleration (1.193) or an undelayed τ·v_f
    # (1.177).
    assert ratios == pytest.approx(np.full(N_FOLLOWERS, analysis.peak_gain), rel=5e-3)
