"""V2V over MAVLink: every node broadcasts its vehicle's state, the plant routes it as
ArduPilot's routing would over a shared radio, and each follower feeds its leader's and its
predecessor's state into ``VehicleController.cooperate`` (lock-step, the robot experiment);
and the road channel (10 Hz beacons, latency, bursty loss) between the rovers."""

from __future__ import annotations

import numpy as np
from mavlink_hil import Platoon, run_lockstep

from bridges.mavlink.node import MavlinkNode
from bridges.mavlink.v2v import V2VSample
from ppc_embedded import Status
from ppc_embedded.sim.v2v import V2VSpec

# Ploeg-style speed feed-forward; on loss the predecessor's speed from the range rate (the
# default 'hold' fallback, fallback_kp 20, loses the robots' band: see the helper's report)
COOPERATIVE = {"predecessor_speed_weight": 1.0, "timeout": 0.5, "fallback": "range_rate"}


def v2v_platoon(
    hil_config,
    platoon_factory,
    key: bytes | None = None,
    cooperative: dict = COOPERATIVE,
    channel: V2VSpec | None = None,
) -> Platoon:
    """Nodes broadcasting their state, each fed its leader's and predecessor's (``cooperative``:
    the keys of the config's ``cooperative:`` section; ``channel``: the plant's road channel,
    None: every message at once)."""
    config = hil_config.replace("cooperative", **cooperative)
    leader_sysid = 1 + config.vehicles  # the plant's: sysid_base + N

    def options(i: int) -> dict:
        return {
            "source_system": i,  # a companion computer shares its vehicle's system id
            "v2v_broadcast": True,
            "v2v_leader": leader_sysid,
            "v2v_predecessor": leader_sysid if i == 1 else i - 1,
            "signing_key": key,
        }

    return platoon_factory(
        config, node_options=options, v2v=True, signing_key=key, v2v_channel=channel
    )


def test_v2v_states_reach_the_controllers(hil_config, platoon_factory):
    platoon = v2v_platoon(hil_config, platoon_factory)
    cut: list[float] = []

    def radio_loss(plant) -> None:  # rover 2's radio fails for 1 s: node 3 loses its V2V
        if plant.leader_started is not None and plant.t >= plant.leader_started + 6 and not cut:
            cut.append(plant.t)
            plant.blackout(2, 1.0)

    platoon.hooks.append(radio_loss)
    run_lockstep(platoon, 16.0)
    assert platoon.plant.leader_sysid == 5 and platoon.plant.v2v_forwarded > 0
    platoon.assert_paper_guarantees()
    for node in platoon.nodes:
        i = node.options.vehicle
        active = [r for r in platoon.ticks[i] if r.state == "active"]
        assert node.v2v_received > len(active), f"node {i}: {node.v2v_received} V2V states"
        # from the first tick on: the node hands the controller its V2V states after the reset
        steady = [r for r in active if not _near(r.t, cut)]
        assert steady and not any(r.flags & Status.V2V_LOST for r in steady), f"node {i}"
    lost = [r for r in platoon.ticks[3] if r.flags & Status.V2V_LOST]
    # lost 0.5 s (cooperative.timeout) after rover 2 was cut off, back when its radio was
    assert lost and min(r.t for r in lost) > cut[0] + 0.45
    assert max(r.t for r in lost) < cut[0] + 1.1


def _near(t: float, cut: list[float]) -> bool:
    return bool(cut) and cut[0] - 0.1 < t < cut[0] + 2.0


def test_v2v_with_signing(hil_config, platoon_factory):
    """Signed links: routed frames keep their signatures, the leader's broadcast is signed."""
    platoon = v2v_platoon(hil_config, platoon_factory, key=bytes(range(32)))
    run_lockstep(platoon, 8.0)
    for node in platoon.nodes:
        assert node.v2v_received > 0 and node.link.bad_signature == 0
    assert all(r.link.bad_signature == 0 for r in platoon.plant.rovers)


def record_arrivals(node: MavlinkNode) -> list[tuple[float, list[V2VSample]]]:
    """Per tick of ``node``: its time and the V2V samples it handed to its controller."""
    ticks: list[tuple[float, list[V2VSample]]] = []
    take = node.inbox.take

    def recorded() -> list[V2VSample]:
        samples = take()
        ticks.append((node.driver.now(), samples))  # lock-step: now() is the tick's time
        return samples

    node.inbox.take = recorded  # type: ignore[method-assign]
    return ticks


def test_road_v2v_10_hz_beacons_bursty_loss_through_the_messages(hil_config, platoon_factory):
    """Issue 20's road channel through the real MAVLink messages (LOCAL_POSITION_NED_COV, and
    DEBUG_VECT with the distance error), the robots' N = 4 at 50 Hz, lock-step, 30 s: 10 Hz
    beacons (each vehicle its own phase), 200 ms latency, 20 % Gilbert-Elliott loss in bursts of
    3 beacons. Per node the predecessor's states arrive at about 10 Hz minus the losses (8 a
    second), the lost beacons come in runs (mean 2-4.5; i.i.d. loss would give 1.25), every
    delivered state is at least 200 ms old at its node, no message is rejected, the plant lost
    about 20 % of the frames, and the gaps stay in (Delta_col, Delta_con). Measured: 83.3 % of
    the states arrived, 66 bursts of 3.00 beacons, the plant lost 19.0 % of the frames, gaps
    0.132-0.288 m (follower 4's true gap leaves its funnel at 11.9 s: not asserted); 14 s."""
    spec = V2VSpec(rate_hz=10.0, delay=0.2, loss=0.2, burst=3.0)
    # the leader's speed fed forward, half the predecessor's distance error (weight 1.0 lost
    # node 4's funnel: latched, its gap opened to 5.3 m); on loss the range-rate fallback
    cooperative = {
        "leader_speed_weight": 1.0,
        "leader_distance_weight": 0.5,
        "timeout": 1.0,
        "fallback": "range_rate",
    }
    platoon = v2v_platoon(hil_config, platoon_factory, cooperative=cooperative, channel=spec)
    arrivals = {node.options.vehicle: record_arrivals(node) for node in platoon.nodes}
    run_lockstep(platoon, 30.0)
    gaps = np.array([s.gaps for s in platoon.steps])
    config = platoon.config
    assert config.collision_gap < gaps.min() and gaps.max() < config.connectivity_gap
    period = round(config.rate_hz / spec.rate_hz)  # 5 ticks per beacon
    runs: list[int] = []
    heard = beacons = 0
    for i, ticks in arrivals.items():
        states = [(t, s) for t, samples in ticks for s in samples if s.role == "predecessor"]
        assert states, f"node {i} got no state"
        ages = [t - s.stamp for t, s in states]
        assert min(ages) >= spec.delay - 1e-6, f"node {i}: a state {min(ages):.3f} s old"
        assert any(s.role == "distance" for _, samples in ticks for s in samples), f"node {i}"
        times = np.array(sorted({t for t, _ in states}))
        apart = np.rint(np.diff(times) * config.rate_hz / period).astype(int)
        assert set(apart) <= set(range(1, 40)), f"node {i}: {sorted(set(apart))} beacons apart"
        runs += [b - 1 for b in apart if b > 1]  # lost beacons in a row
        heard += len(times)
        beacons += round((times[-1] - times[0]) * spec.rate_hz) + 1
    share = heard / beacons
    assert 0.74 < share < 0.86, f"{share:.3f} of the states arrived"  # 20 % lost
    assert 2.0 < np.mean(runs) < 4.5, f"mean burst {np.mean(runs):.2f} beacons"
    plant = platoon.plant
    lost, delivered = plant.v2v_lost, plant.v2v_delivered
    assert 0.15 < lost / (lost + delivered) < 0.25, f"plant lost {lost} of {lost + delivered}"
    for node in platoon.nodes:
        i = node.options.vehicle
        assert node.engaged_at is not None and node.fault is None, f"node {i}: {node.reports}"
        assert node.controller.v2v_rejected == 0 and node.inbox.dropped == 0
        assert node.link.bad_data == 0 and node.link.bad_signature == 0
