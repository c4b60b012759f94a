"""The network ACC profile on real SUMO networks: set speed, bounds, the road's rules, penetration.

Networks: SUMO's own shipped ``tools/game/ramp.sumocfg`` (a motorway with on- and
off-ramps, cars and trucks; nobody here wrote it) and the generated corridor
(:mod:`sumo_scenarios.corridor`: an on-ramp without priority, a lane drop, a
traffic light with cross traffic).
"""

from __future__ import annotations

import math
import re

import numpy as np
import pytest

from acc_controller.controller import AccController, SensorReadings, avoidance_demand
from acc_controller.network_profile import NetworkProfile
from acc_controller.parameters import EXAMPLE_CONTROLLER, ResponseParams, SensingParams
from acc_controller.validation import ParameterError
from analysis.traffic.standstill import longest_free_standstill_s
from runner.sumo.fleet import FleetSelection
from runner.sumo.plug import run_plugged
from sumo_scenarios.corridor import corridor_config, corridor_network
from sumo_scenarios.shipped import GAME_DIR

RAMP = GAME_DIR / "ramp.sumocfg"
STEP = ["--step-length", "0.1", "--collision.mingap-factor", "0", "--collision.action", "warn"]


# ---------------------------------------------------------------- pure parts
@pytest.mark.parametrize(
    "kwargs, message",
    [
        ({"min_accel": 0.5}, "min_accel must be"),
        ({"max_accel": -1.0}, "max_accel must be"),
        ({"set_speed": 0.0}, "set_speed must be"),
        ({"jerk_limit": 0.0}, "jerk_limit must be"),
        ({"handover_time": -1.0}, "handover_time"),
        ({"reference_length": 0.0}, "reference_length"),
        ({"pull_out": 1}, "pull_out must be True or False"),
    ],
)
def test_profile_refuses_impossible_values(kwargs, message):
    with pytest.raises(ParameterError, match=message):
        NetworkProfile(**kwargs)


def test_handover_range_is_the_comfortable_braking_distance_plus_margins():
    # Closed form: (v² - v_t²)/(2·b) + v·T + d with b = 3.5, T = 2 s, d = 10 m.
    profile = NetworkProfile()
    assert profile.handover_range(30.0, 10.0) == pytest.approx((900 - 100) / 7 + 60 + 10, rel=1e-12)
    assert profile.handover_range(10.0, 30.0) == pytest.approx(
        20 + 10, rel=1e-12
    )  # faster target: margins only


@pytest.mark.parametrize("penetration", [0.0, 0.3, 1.0])
def test_penetration_draws_a_seeded_share(penetration):
    ids = [f"veh{i}" for i in range(10_000)]
    pick = FleetSelection(vtypes=("x",), penetration=penetration, seed=7)
    share = np.mean([pick.chosen(v) for v in ids])
    # Binomial reference: the share is within 4 standard deviations of P.
    assert abs(share - penetration) <= 4 * math.sqrt(penetration * (1 - penetration) / len(ids)) + 1e-12
    again = FleetSelection(vtypes=("x",), penetration=penetration, seed=7)
    assert [again.chosen(v) for v in ids[:500]] == [pick.chosen(v) for v in ids[:500]]
    if 0 < penetration < 1:
        other = FleetSelection(vtypes=("x",), penetration=penetration, seed=8)
        assert [other.chosen(v) for v in ids[:500]] != [pick.chosen(v) for v in ids[:500]]


def test_avoidance_demand_closed_forms():
    # (a) constant-speed leader: a = -(Δv)²/(2·room) = -(10)²/(2·20) = -2.5.
    # (b) leader at 10 m/s braking at -5 stops in 2 s, before the speeds match (2·room/Δv = 8 s):
    #     stop within room + 10 m: -(20²)/(2·(30 + 10)) = -5.
    got = avoidance_demand(
        np.array([20.0, 30.0]), np.array([20.0, 20.0]), np.array([10.0, 10.0]), np.array([0.0, -5.0])
    )
    np.testing.assert_allclose(got, [-2.5, -5.0], rtol=1e-12)
    # Not closing in and the leader not braking: nothing to avoid.
    assert avoidance_demand(np.array([5.0]), np.array([10.0]), np.array([12.0]), np.array([1.0]))[0] == 0.0


def test_cruise_reaches_the_set_speed_within_bounds_and_never_passes_it():
    profile = NetworkProfile()
    ctrl = AccController(
        0.1, SensingParams(delay=0.3), ResponseParams(), demand_bounds=profile.demand_bounds,
        cap_at_desired_speed=True, avoidance_spacing=profile.avoidance_spacing,
    )  # fmt: skip
    ctrl.add(np.array([10.0]), EXAMPLE_CONTROLLER)
    ctrl.set_desired_speed(np.array([25.0]))
    none = SensorReadings(np.zeros(1), np.zeros(1), np.array([-1]), np.zeros(1, dtype=np.int64))
    speeds = [ctrl.step(none)[0] for _ in range(400)]
    accel = np.diff([10.0, *speeds]) / 0.1
    assert max(speeds) <= 25.0 + 1e-12 and speeds[-1] == pytest.approx(25.0, abs=1e-3)
    assert accel.max() <= 2.0 + 1e-9 and accel.min() >= -3.5 - 1e-9
    # Reference: with the demand at its bound +2 the speed from 10 to 25 m/s takes at least 7.5 s.
    assert np.argmax(np.asarray(speeds) > 24.9) * 0.1 >= 7.5


# ---------------------------------------------------------------- real networks
def _realised_accel(states):
    """Per vehicle, (v[k+1] - v[k])/h from the recorded speeds, with the row of the later step and
    whether the step's demand was the take-over braking's (the ``law`` of the earlier row)."""
    s = states.sort_values(["vehicle", "time"])
    dv = s.groupby("vehicle").speed_mps.diff()
    dt = s.groupby("vehicle").time.diff()
    takeover = s.groupby("vehicle").law.shift() == "takeover"
    ok = dt.between(0.099, 0.101)
    return s[ok], (dv / dt)[ok], takeover[ok]


def _check_drives_like_an_acc(result, profile, alone):
    states = result.states
    assert len(states) > 1000
    # Never above its set speed (+0.1 m/s, the tolerance).
    assert (states.speed_mps <= states.set_speed_mps + 0.1).all()
    rows, accel, takeover = _realised_accel(states)
    # Inside the bounds except where SUMO's safe speed (a zone) or the take-over braking acted,
    # and those steps are counted.
    free = (rows.road_set == "") & ~takeover
    assert takeover.sum() <= result.traffic["takeover_vehicle_steps"]
    assert accel[free].max() <= profile.max_accel + 1e-6
    assert accel[free].min() >= profile.min_accel - 1e-6
    traffic = result.traffic
    # No vehicle lost that SUMO alone does not lose.
    assert traffic["teleported"] <= alone.traffic["teleported"]
    # (Vehicles waiting over 60 s are not asserted: on ramp.sumocfg the ACC adds some; the README
    # reports the measured counts beside SUMO alone's.)
    assert traffic["emergency_stops"] <= alone.traffic["emergency_stops"]
    return traffic


RAMP_END = 200.0  # s


@pytest.fixture(scope="module")
def ramp_alone():
    return run_plugged(RAMP, params=EXAMPLE_CONTROLLER, sensing=SensingParams(delay=0.0),
                       response=ResponseParams(), end=RAMP_END, sumo_args=STEP, driver="sumo")  # fmt: skip


@pytest.mark.parametrize("penetration", [0.3, 1.0])
def test_shipped_ramp_scenario_with_the_network_profile(ramp_alone, penetration):
    profile = NetworkProfile()
    result = run_plugged(
        RAMP, vclasses=("passenger",), penetration=penetration, seed=1, profile=profile,
        params=EXAMPLE_CONTROLLER, sensing=SensingParams(delay=0.0), response=ResponseParams(),
        end=RAMP_END, sumo_args=STEP,
    )  # fmt: skip
    traffic = _check_drives_like_an_acc(result, profile, ramp_alone)
    assert traffic["acc_law_share"] >= 0.8  # the target on motorway scenarios
    # θ = 0: no collision (the acceptance). With every car controlled this needs the
    # take-over: without it the first rear-end collisions come at 194-200 s (measured, 15 in 400 s;
    # docs/network.md), inside this 200 s run.
    assert len(result.collisions) == 0
    assert set(result.collisions.acc_role) <= {"rear", "victim", "junction", "lateral"}
    # Every controlled vehicle-step is either the ACC's own law or counted as the road's.
    road = sum(traffic["road_vehicle_steps"].values())
    assert (result.states.road_set != "").sum() <= road
    # The share is exactly what neither the road nor the take-over set.
    other = road + traffic["takeover_vehicle_steps"]
    assert traffic["acc_law_share"] == pytest.approx(1 - other / traffic["vehicle_steps"], rel=1e-12)
    if penetration == 1:
        # Vehicles merge from the on-ramp's acceleration lane in front of controlled ones: the
        # ACC followed some of them before they were in its lane.
        assert traffic["yield_vehicle_steps"] > 0
    # the states mark each of those steps, and no row whose sensed vehicle is SUMO's leader
    states = result.states
    assert int(states.yielding.sum()) == traffic["yield_vehicle_steps"]
    lane_of = states.set_index(["time", "vehicle"]).lane
    both = states[states.yielding & states.target.isin(states.vehicle)]
    target_lanes = lane_of.reindex(list(zip(both.time, both.target))).to_numpy()
    assert (target_lanes != both.lane.to_numpy()).all()


def test_penetration_and_seed_choose_the_same_vehicles_twice():
    kwargs = dict(vclasses=("passenger",), penetration=0.3, seed=5, profile=NetworkProfile(),
                  params=EXAMPLE_CONTROLLER, sensing=SensingParams(delay=0.0), response=ResponseParams(),
                  end=40.0, sumo_args=STEP)  # fmt: skip
    first, second = run_plugged(RAMP, **kwargs), run_plugged(RAMP, **kwargs)
    assert first.controlled == second.controlled and first.controlled
    assert first.states.equals(second.states)
    departed = first.traffic["departed"]
    # Reference: a binomial share of the departed vehicles (all are passenger class here).
    assert abs(len(first.controlled) / departed - 0.3) <= 4 * math.sqrt(0.21 / departed)


@pytest.fixture(scope="module")
def corridor(tmp_path_factory):
    return corridor_config(tmp_path_factory.mktemp("corridor"), end=250.0)


def test_generated_corridor_ramp_lane_drop_and_traffic_light(corridor):
    profile = NetworkProfile()
    alone = run_plugged(corridor, params=EXAMPLE_CONTROLLER, sensing=SensingParams(delay=0.0),
                        response=ResponseParams(), sumo_args=STEP, driver="sumo")  # fmt: skip
    result = run_plugged(
        corridor, vclasses=("passenger",), penetration=1.0, seed=1, profile=profile,
        params=EXAMPLE_CONTROLLER, sensing=SensingParams(delay=0.0), response=ResponseParams(),
        sumo_args=STEP,
    )  # fmt: skip
    traffic = _check_drives_like_an_acc(result, profile, alone)
    # The road's rules acted: vehicles waited at the red light and yielded at the ramp's junction.
    assert traffic["road_vehicle_steps"]["traffic_light"] > 0
    assert traffic["road_vehicle_steps"]["junction"] > 0
    # Nobody ran the red light into the cross traffic.
    assert not (result.collisions.acc_role == "junction").any()
    assert traffic["arrived_controlled"] > 0


@pytest.mark.parametrize("driver", ["plugin", "sumo-acc", "sumo"])
def test_progress_is_reported_every_100_steps_for_every_driver(corridor, driver):
    """``progress`` gets SUMO's time every 100 steps and the vehicles the driver controls then.

    Reference: SUMO's own vehicle list at the same moments, its passenger-class vehicles (every
    one is chosen; the corridor's trucks are not), and 0 for SUMO alone. Before, the baseline
    drivers (``plug --baseline``) reported no progress at all.
    """
    import libsumo

    def cars_in_network() -> int:
        return sum(libsumo.vehicle.getVehicleClass(v) == "passenger" for v in libsumo.vehicle.getIDList())

    calls = []
    run_plugged(
        corridor, vclasses=("passenger",), penetration=1.0, seed=1, profile=NetworkProfile(),
        params=EXAMPLE_CONTROLLER, sensing=SensingParams(delay=0.0), response=ResponseParams(),
        sumo_args=STEP, end=30.0, driver=driver,
        progress=lambda t, n: calls.append((t, n, cars_in_network())),
    )  # fmt: skip
    assert [t for t, _, _ in calls] == pytest.approx([10.0, 20.0, 30.0])
    for _, controlled, present in calls:
        assert present > 0
        assert controlled == (0 if driver == "sumo" else present)


@pytest.mark.parametrize("delay", [0.0, 0.1, 0.3])
def test_delayed_network_acc_still_collides_where_the_bounded_model_says(delay):
    """On a straight road the profile's set speed, collision avoidance and zones do not rescue the
    delayed ACC: SUMO with the network profile gives the outcome of the exact engine with the same
    demand bounds (analysis.engine.bounded, an independent event solver) for the study's aggressive cut-in
    under max braking at the profile's bound. Measured: min gaps within 0.01 m, TTC within 2 ms;
    the tolerance (0.05 m, one step for the TTC) is the O(h²) hold error at h = 0.1 s.

    The ACC's own authority only (``takeover=False``): the bounded model has no driver or emergency
    brake taking over; with the take-over the outcome changes (the next test)."""
    from analysis.engine.exact import evaluate
    from runner.sumo.simulation import run_cutin
    from sumo_scenarios.files import load_scenario

    scenario = load_scenario(
        "aggressive", {"response.mode": "max-braking", "response.max_braking": -3.5, "sensing.delay": delay}
    )
    profile = NetworkProfile(reference_length=scenario.vehicle.length, takeover=False)
    analytic = evaluate(scenario, demand_bounds=profile.demand_bounds)
    sumo = run_cutin(scenario, profile=profile).outcome
    assert sumo.collision == analytic.collision
    assert sumo.min_gap == pytest.approx(analytic.min_gap, abs=0.05)
    if analytic.collision:
        assert sumo.ttc == pytest.approx(analytic.ttc, abs=scenario.time.step)
    assert analytic.collision == (delay == 0.3)  # the delay, not the road, decides here


def test_take_over_braking_rescues_the_delayed_cut_in_the_bounded_model_loses():
    """A finding, not a tolerance: the take-over braking (beyond the comfort bound where the collision
    avoidance needs more, up to the vType's emergencyDecel) turns the θ = 0.3 s collision of the
    aggressive cut-in that the bounded exact engine predicts (and SUMO reproduces without the
    take-over, previous test) into a near miss. Reference: the bounded engine's collision at the
    comfort bound; the same run with the take-over is collision-free with a positive gap."""
    from analysis.engine.exact import evaluate
    from runner.sumo.simulation import run_cutin
    from sumo_scenarios.files import load_scenario

    scenario = load_scenario(
        "aggressive", {"response.mode": "max-braking", "response.max_braking": -3.5, "sensing.delay": 0.3}
    )
    profile = NetworkProfile(reference_length=scenario.vehicle.length)
    assert evaluate(scenario, demand_bounds=profile.demand_bounds).collision
    run = run_cutin(scenario, profile=profile)
    assert not run.outcome.collision and run.outcome.min_gap > 0
    # The rescue needed more than the comfort bound: the follower's realised deceleration passed it.
    follower = run.columns["vehicle"] == "follower"
    assert run.columns["acceleration"][follower].min() < profile.min_accel - 0.5


def test_stuck_vehicles_at_the_road_are_the_heads_of_the_queues(tmp_path):
    """A red light held for 150 s: every queued vehicle waits over 60 s, only the one at the stop line is held by the road.

    Independent count: the cross road ``FD`` has one lane, so one vehicle stands at the stop
    line of the red light and all others behind it (SUMO alone drives, so the count does not
    depend on the controller). A vehicle parked 25 m beyond the light is ahead of the first
    one but not within 10 m: it must not make the first one a queued vehicle (SUMO's
    ``getLeader`` returns leaders beyond the distance asked for).
    """
    config = corridor_config(tmp_path, main_flow=0.0, ramp_flow=0.0, cross_flow=600.0, end=160.0)
    net = corridor_network()
    logic = re.search(r'<tlLogic id="D".*?</tlLogic>', net.read_text(), re.S).group(0)
    n_links = len(re.search(r'state="([^"]+)"', logic).group(1))
    red = tmp_path / "red.add.xml"
    red.write_text(
        '<additional><tlLogic id="D" type="static" programID="red" offset="0">'
        f'<phase duration="200" state="{"r" * n_links}"/></tlLogic>'
        '<route id="beyond" edges="DG"/><vehicle id="parked" route="beyond" depart="0" departPos="25">'
        '<stop lane="DG_0" endPos="30" duration="1000"/></vehicle></additional>'
    )
    result = run_plugged(
        config, vclasses=("passenger",), params=EXAMPLE_CONTROLLER, sensing=SensingParams(),
        response=ResponseParams(), profile=NetworkProfile(), driver="sumo",
        sumo_args=["--additional-files", str(red), "--time-to-teleport", "-1"],
    )  # fmt: skip
    assert result.traffic["stuck"] >= 5
    assert result.traffic["stuck_at_road"] == 1
    assert 5 <= result.traffic["mean_vehicles_in_network"] <= result.traffic["departed"]


def _lane_length(net_xml: str, lane: str) -> float:
    return float(re.search(rf'<lane id="{re.escape(lane)}"[^>]*length="([0-9.]+)"', net_xml).group(1))


def test_the_acceleration_lane_of_an_edge_ahead_is_announced_and_its_vehicles_are_let_in():
    """Every car controlled on SUMO's ``ramp.sumocfg``: nobody stands at the end of the acceleration lane.

    The on-ramp's acceleration lane ``gneE7_0`` begins on the edge after ``gneE3`` (it has no
    outgoing link); SUMO's ``getBestLanes`` names it only on ``gneE7``, 110.7 m before its end,
    where a car at 28 m/s can no longer stop within the comfort bound (112 m). Announced from
    ``gneE3``, the merging vehicles are followed before the ACC is beside them. Before this
    (measured, 400 s, seed 1): 5 vehicles waited over 60 s at the lane's end, among them a
    truck for about 75 s, while controlled cars passed beside it.

    Independent reference for the announced point: the lane lengths of the network file
    (``gneE3_0`` + the junction lane + ``gneE7_0``).

    No collision at θ = 0: with the earlier merges the traffic at ``gneJ14`` changes, and
    without the hand-over for junction foes (a leader SUMO reports with a negative gap on
    another lane) a controlled truck on the priority approach ran into a vehicle merging from
    the yield link at 339 s (measured; SUMO seeds 1-3 had none either way).
    """
    from runner.sumo.road import _MERGE_RIGHT, RoadWatch

    result = run_plugged(
        RAMP, vclasses=("passenger",), penetration=1.0, seed=1, profile=NetworkProfile(),
        params=EXAMPLE_CONTROLLER, sensing=SensingParams(delay=0.0), response=ResponseParams(),
        end=400.0, sumo_args=STEP,
    )  # fmt: skip
    states = result.states
    assert len(result.collisions) == 0
    # The ACC followed a merging vehicle while still on the edge before the acceleration lane.
    upstream = states[states.yielding & states.lane.str.startswith("gneE3_")]
    assert len(upstream) > 0
    assert set(states.target[upstream.index]) & set(states.vehicle[states.lane == "gneE7_0"])
    # Nobody stands a minute at the lane's end with nothing within 15 m ahead (a queue on the
    # acceleration lane is traffic, not the road holding a vehicle). Before: 80.1 s; now 28 s.
    assert longest_free_standstill_s(states, "gneE7_0", step_s=0.1) < 60.0

    # The announced merge point is where the network file puts the lane's end.
    import libsumo

    net_xml = (RAMP.parent / "ramp" / "ramp.net.xml").read_text()
    libsumo.start(["sumo", "-c", str(RAMP), "--step-length", "0.1", "--no-step-log", "--no-warnings"])
    try:
        watch = RoadWatch(libsumo, NetworkProfile())
        for _ in range(600):
            libsumo.simulationStep()
            on_e3 = [v for v in libsumo.vehicle.getIDList() if libsumo.vehicle.getLaneID(v) == "gneE3_0"]
            if on_e3:
                break
        watch.add(on_e3[:1])
        watch.update(on_e3[:1], np.array([libsumo.vehicle.getSpeed(on_e3[0])]))
    finally:
        libsumo.close()
    merge = watch._poi_kind[0] == _MERGE_RIGHT
    expected = sum(_lane_length(net_xml, lane) for lane in ("gneE3_0", ":gneJ4_1_0", "gneE7_0"))
    assert watch._poi_offset[0][merge] == pytest.approx([expected], abs=1e-6)
    assert watch.merge_lanes[watch._poi_lane[0][merge][0]] == "gneE7_0"


def test_a_car_slowing_to_let_a_merging_vehicle_in_keeps_letting_it_in():
    """SUMO seed 4 of ``ramp.sumocfg``, every car controlled: nobody stands a minute at the lane's end.

    A slow wave passes the end of the acceleration lane ``gneE7_0`` at 1-4 m/s while a car stands
    there. The range in which a controlled car on ``gneE7_1`` looks for merging vehicles shrinks
    with its speed (the hand-over range of the merge point, 15 m at 2.6 m/s): before the merge
    point stayed in range until the car passed it, each car came within range, began to yield,
    slowed, dropped out of range, followed its own leader again and drove past (scratch trace:
    ``highway1.158`` yielding at 93.6 m, not at 94.4 m, yielding at 95.2 m, then past), and the
    car stood at the lane's end for 77 s (seed spread of the ramp, θ = 0, before: 14.9-77.1 s over
    SUMO seeds 1-6; after: 3.4-8.8 s). The bound is the one that counts a vehicle as stuck (60 s).
    """
    result = run_plugged(
        RAMP, vclasses=("passenger",), penetration=1.0, seed=1, profile=NetworkProfile(),
        params=EXAMPLE_CONTROLLER, sensing=SensingParams(delay=0.0), response=ResponseParams(),
        end=360.0, sumo_args=[*STEP, "--seed", "4"],
    )  # fmt: skip
    assert longest_free_standstill_s(result.states, "gneE7_0", step_s=0.1) < 60.0
    assert result.traffic["yield_vehicle_steps"] > 0


def test_an_acceleration_lane_on_ramp_loses_nobody(tmp_path):
    """The corridor with its on-ramp as an acceleration lane, every car controlled, θ = 0.

    Reference: SUMO alone on the same configuration. Nobody is teleported or waits over 60 s
    that SUMO alone does not have, nobody stands a minute at the acceleration lane's end, the
    ACC lets the ramp's vehicles in, no collision. (With the default yield on-ramp, whose link
    conflicts with all three lanes, the queue on the ramp is what SUMO teleports: 11 vehicles in
    SUMO seed 3 of 4 at 600 s; with the acceleration lane none in seeds 1-4, seed spread.)
    """
    config = corridor_config(tmp_path, end=300.0, on_ramp="acceleration-lane")
    kwargs = dict(
        vclasses=("passenger",), penetration=1.0, seed=1, profile=NetworkProfile(), params=EXAMPLE_CONTROLLER,
        sensing=SensingParams(delay=0.0), response=ResponseParams(), sumo_args=STEP,
    )  # fmt: skip
    alone = run_plugged(config, driver="sumo", **kwargs)
    result = run_plugged(config, **kwargs)
    traffic = result.traffic
    assert traffic["teleported"] <= alone.traffic["teleported"] == 0
    assert traffic["stuck"] <= alone.traffic["stuck"]
    assert traffic["emergency_stops"] <= alone.traffic["emergency_stops"]
    assert len(result.collisions) == 0
    assert traffic["yield_vehicle_steps"] > 0
    assert longest_free_standstill_s(result.states, "BB2_0", step_s=0.1) < 60.0


def test_junction_lanes_that_merge_inside_the_junction_are_handed_over():
    """Two junction lanes leading into one lane: a controlled vehicle on either is handed over to SUMO.

    On ``ramp.sumocfg`` the off-ramp's yield link and the on-ramp's priority link of ``gneJ14`` both
    end on ``gneE18_0``. Two vehicles crawling through them in a queue both sense the vehicle ahead
    on ``gneE18_0``, not each other (side by side, neither is the other's leader); in free mode
    the priority one drove on while the other entered beside it. Found as a collision (every car
    controlled, the example set with ``ka = 0``, θ = 0.3 s, SUMO seed 2: at 377.7 s, measured
    on the code before); SUMO's safe speed and right of way inside the zone keep them apart.

    Independent reference for which junction lanes merge: the network file's connections.
    """
    import dataclasses
    import xml.etree.ElementTree as ET
    from collections import defaultdict

    import libsumo

    from runner.sumo.road import RoadWatch

    into: dict[tuple[str, str], set[str]] = defaultdict(set)
    for connection in ET.parse(RAMP.parent / "ramp" / "ramp.net.xml").getroot().iter("connection"):
        origin = connection.get("from")
        if origin.startswith(":"):
            into[(connection.get("to"), connection.get("toLane"))].add(
                f"{origin}_{connection.get('fromLane')}"
            )
    merging = {lane for lanes in into.values() if len(lanes) > 1 for lane in lanes}
    internal = {lane for lanes in into.values() for lane in lanes}
    assert merging == {":gneJ14_0_0", ":gneJ14_1_0"}
    libsumo.start(["sumo", "-c", str(RAMP), "--no-step-log", "--no-warnings"])
    try:
        watch = RoadWatch(libsumo, NetworkProfile())
        assert {lane for lane in internal if watch._merges_inside(lane)} == merging
    finally:
        libsumo.close()

    result = run_plugged(
        RAMP, vclasses=("passenger",), penetration=1.0, seed=1, profile=NetworkProfile(),
        params=dataclasses.replace(EXAMPLE_CONTROLLER, ka=0.0), sensing=SensingParams(delay=0.3),
        response=ResponseParams(), end=380.0, sumo_args=[*STEP, "--seed", "2", "--no-warnings"],
    )  # fmt: skip
    assert len(result.collisions) == 0


def _yield_line_scenario(folder):
    """The corridor with one car on the on-ramp and a priority stream with one gap.

    An uncontrolled stream (vClass ``delivery``, ``sigma = 0``: deterministic) on the main
    road's two through lanes, departing one vehicle every 1.5 s until 69 s and again from 76 s
    (about 40 s later at ``B``): the car that departs onto the on-ramp at 60 s stops at the
    yield line of ``B`` and can go only in the gap.
    """
    config = corridor_config(folder, main_flow=0.0, ramp_flow=0.0, cross_flow=0.0, end=160.0)
    departures = [k * 1.5 for k in range(47)] + [76.0 + k * 1.5 for k in range(20)]
    stream = "".join(
        f'<vehicle id="m{k}" type="stream" route="m" depart="{t:.1f}" departLane="{1 + k % 2}" '
        'departSpeed="max"/>'
        for k, t in enumerate(departures)
    )
    extra = folder / "stream.add.xml"
    extra.write_text(
        '<additional><vType id="stream" vClass="delivery" sigma="0" speedDev="0" maxSpeed="25"/>'
        '<route id="m" edges="AB BC CD DE"/><route id="r" edges="RB BC CD DE"/>'
        f'<vehicle id="car" route="r" depart="60" departSpeed="max"/>{stream}</additional>'
    )
    return config, [*STEP, "--additional-files", str(extra)]


def test_the_driver_pulls_out_from_a_yield_line_as_sumos_own_driver_does(tmp_path):
    """Halted at the yield line, the car is SUMO's driver's until it is across; then the ACC's again.

    Reference: SUMO alone on the same scenario (its own driver all the way, read from SUMO's
    ``--fcd-output``): from the standstill at the line the controlled car enters the junction at
    the same step and at the same speeds, and every such step is counted as the road's
    (``pull_out``). On the corridor's saturated on-ramp the ACC's own start (actuation lag,
    comfort bound) lost gaps SUMO had granted; every creep restarted the waiting time from
    which SUMO's drivers grow impatient, and the queue behind was teleported (docs/network.md).
    """
    import xml.etree.ElementTree as ET

    config, args = _yield_line_scenario(tmp_path)
    fcd = tmp_path / "fcd.xml"
    run_plugged(
        config, params=EXAMPLE_CONTROLLER, sensing=SensingParams(delay=0.0), response=ResponseParams(),
        sumo_args=[*args, "--fcd-output", str(fcd), "--device.fcd.explicit", "car",
                   "--device.fcd.probability", "0", "--precision", "6"], driver="sumo",
    )  # fmt: skip
    alone = {
        round(float(state.get("time")), 1): (state[0].get("lane"), float(state[0].get("speed")))
        for state in ET.parse(fcd).getroot()
        if len(state)
    }
    entered_alone = min(t for t, (lane, _) in alone.items() if lane.startswith(":B_"))

    def plugged(profile):
        result = run_plugged(
            config, vclasses=("passenger",), profile=profile, params=EXAMPLE_CONTROLLER,
            sensing=SensingParams(delay=0.0), response=ResponseParams(), sumo_args=args,
        )  # fmt: skip
        states = result.states[result.states.vehicle == "car"].reset_index(drop=True)
        entered = float(states.time[states.lane.str.startswith(":B_")].min())
        return result.traffic, states, entered

    traffic, states, entered = plugged(NetworkProfile())
    released = states[states.road_set == "pull_out"]
    assert traffic["road_vehicle_steps"]["pull_out"] == len(released) > 0
    # Released at a standstill at the line (at most 2 m before the on-ramp's end) ...
    first = released.iloc[0]
    assert first.lane == "RB_0" and first.speed_mps <= 0.1
    assert states.time[states.road_set == "junction"].max() < first.time  # held by SUMO before
    # ... the same start as SUMO's driver: the junction at the same step, the same speeds ...
    assert entered == pytest.approx(entered_alone)
    # No command while SUMO's driver drives; on the lane beyond, the ACC commands the next step.
    assert released.commanded_speed_mps.iloc[:-1].isna().all()
    assert released.lane.iloc[-1] == "BC_0" and released.commanded_speed_mps.iloc[-1] > 0
    start = released[released.time >= entered]
    assert len(start) > 20
    reference = np.array([alone[round(t, 1)][1] for t in start.time])
    np.testing.assert_allclose(start.speed_mps.to_numpy(), reference, atol=1e-5)
    # ... and released until the first step on the lane beyond the junction: the ACC drives on.
    assert set(released.lane) == {"RB_0", ":B_0_0", "BC_0"}
    beyond = states[states.lane == "BC_0"]
    assert (beyond.road_set.iloc[1:] != "pull_out").all() and len(beyond) > 50
    # The ACC's commands are sent and realised again (outside zones, exactly) ...
    free = beyond.road_set.to_numpy()[1:] == ""  # SUMO did not lower the next speed
    assert free[0]  # the hand-back's own command among them
    np.testing.assert_array_equal(
        beyond.speed_mps.to_numpy()[1:][free], beyond.commanded_speed_mps.to_numpy()[:-1][free]
    )
    # ... continuing from the acceleration SUMO's driver left it with, within the ACC's bound.
    hand_back = released.iloc[-1]
    assert hand_back.accel_mps2 == pytest.approx(NetworkProfile().max_accel)  # SUMO's 2.6, clipped
    next_accel = (beyond.speed_mps.iloc[1] - beyond.speed_mps.iloc[0]) / 0.1
    assert 1.5 < next_accel <= NetworkProfile().max_accel + 1e-9

    # Without it the ACC starts itself, slower than SUMO's driver (actuation lag, comfort bound).
    traffic, states, entered = plugged(NetworkProfile(pull_out=False))
    assert traffic["road_vehicle_steps"]["pull_out"] == 0
    assert entered > entered_alone
