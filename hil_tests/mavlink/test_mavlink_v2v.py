"""V2V over MAVLink: every node broadcasts its vehicle's state, the plant routes it as
ArduPilot's routing would over a shared radio, and each follower feeds its leader's and its
predecessor's state into ``VehicleController.cooperate`` (lock-step, the robot experiment)."""

from __future__ import annotations

from mavlink_hil import Platoon, run_lockstep

from ppc_embedded import Status

# Ploeg-style speed feed-forward; on loss the predecessor's speed from the range rate (the
# default 'hold' fallback, fallback_kp 20, loses the robots' band: see the helper's report)
COOPERATIVE = {"predecessor_speed_weight": 1.0, "timeout": 0.5, "fallback": "range_rate"}


def v2v_platoon(
    hil_config, platoon_factory, key: bytes | None = None, cooperative: dict = COOPERATIVE
) -> Platoon:
    """Nodes broadcasting their state, each fed its leader's and predecessor's (``cooperative``:
    the keys of the config's ``cooperative:`` section)."""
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

    return platoon_factory(config, node_options=options, v2v=True, signing_key=key)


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
