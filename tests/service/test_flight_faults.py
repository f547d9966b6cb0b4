"""Faults over real UDP against vehicle_sim: lossy, late links; a follower's link cut and
restored; signing with an unsigned impostor on the same port. Judged from ground truth."""

from __future__ import annotations

import asyncio
import time
from pathlib import Path
from typing import Any

import pytest
import yaml
from pymavlink import mavutil
from pymavlink.dialects.v20 import common as mavlink

from guidance.events import EventKind, Phase

pytestmark = pytest.mark.slow


async def wait_for(cond: Any, timeout_s: float = 60.0, step_s: float = 0.02) -> None:
    loop = asyncio.get_running_loop()
    end = loop.time() + timeout_s
    while not cond():
        if loop.time() > end:
            raise TimeoutError("condition not met")
        await asyncio.sleep(step_s)


# A contact in 3 runs of 41 until 2026-12-12 (19 of 19 clean before the day's E1 rules); in
# the 60 runs recorded then: at the target (aircraft station keeping, frozen on their last
# heading or flying straight by D22 into a neighbour; the fleet handed back while two
# converged) and twice mid-flight (an aircraft in a limit cycle at the full turn rate into an
# obstacle: its reversing turn predicted on across the latency). With core keep_arrived,
# D22 giving way to E4, the clear-moment hand-back and the prediction not past the heading
# last sent: 60 of 60 clean, c_min 0.42-0.74 m, s_min 0.24-0.94 m. On 2026-12-13 (RESULTS):
# with a busy process beside it, a lost OFFBOARD ACK left an aircraft outside the law into o1
# (now confirmed by the heartbeat too) and station keepers met on their ways onto their
# loiter circles (now judged before the hand-back); then 100 of 100. Unloaded, 74 of 78:
# 4 margin misses (0.14-0.23 m, no contact) by the rear aircraft, held at its start by a
# lost OFFBOARD command until the resend a second later, catching up at 4 m/s past o1. With
# the switch first resent after 0.3 s: 39 of 40, one contact of station keepers at the
# target (issue 4's known defect; this test fails then).
# the faults of the lossy-links flight on every link (also bench/bench_flights.py's `lossy`)
LOSSY_LINK = {"loss": 0.10, "latency_s": 0.05, "jitter_s": 0.02}


async def test_lossy_late_links_obstacle_mission_completes_without_collision(fly: Any) -> None:
    """S1 with 10 % loss and 50 +- 20 ms latency (simulated time) on every link, both ways."""
    seen: dict[str, Any] = {}

    async def during(service: Any, sim: Any) -> None:
        for a in sim.ids:
            sim.inject_fault(a, **LOSSY_LINK)
        await wait_for(lambda: service.law is not None)
        await wait_for(lambda: service.t_s > 3.0)
        seen["stats"] = {a: sim.stats(a) for a in sim.ids}

    flight = await fly("paper-fig8-obstacles.yaml", "px4", during=during, command_retries=5)
    m = flight.metrics
    assert flight.result.reason == "arrived", flight.result.phases
    assert m is not None and m["collisions"] == 0, m["contacts"]
    assert flight.sim_collisions == []
    # the issue asks for no collision; the safety margin m_s holds too (c_min >= 0.42 m in
    # the 60 runs measured)
    assert m["min_clearance_m"] >= flight.config.scenario.params.m_s_m, m[
        "min_clearance_per_aircraft_m"
    ]
    assert m["min_separation_m"] >= flight.config.scenario.params.d_coll_u_m
    # the faults were really there: about 10 % of what was offered was dropped, judged over
    # the fleet per direction (one link's ~125 inbound datagrams by 3 s give a binomial
    # spread too wide for a per-link bound: 5 of 125 happens; the simulator's own tests
    # check the per-link loss rate on larger samples)
    for way in ("in", "out"):
        offered = sum(st[f"{way}_offered"] for st in seen["stats"].values())
        dropped = sum(st[f"{way}_dropped"] for st in seen["stats"].values())
        # 4.5 standard deviations of the binomial around 10 %
        half = 4.5 * (0.1 * 0.9 / offered) ** 0.5
        assert offered > 500 and abs(dropped / offered - 0.10) < half, (way, seen["stats"])
    assert set(flight.result.phases.values()) == {Phase.HANDED_BACK}


# three times the latency: on the arc of each sample's turn (the prediction before
# the one through the setpoints sent) S1 took 50 ms each way, not 100 (most flights ran to
# their duration, an aircraft circling its slot) nor 150 (contacts in every PX4 run); through
# the setpoints, 6 of 6 in by 11.1 s at 150 ms (bench/RESULTS.md, 2026-12-13)
SLOW_LINK = {"loss": 0.10, "latency_s": 0.15, "jitter_s": 0.02}


@pytest.mark.parametrize("flavour", ["px4", "ardupilot"])
async def test_a_150_ms_link_each_way_still_brings_s1_in(fly: Any, flavour: str) -> None:
    """S1 with 10 % loss and 150 +- 20 ms latency on every link, both ways: the round trip
    of six control ticks is predicted across, and the fleet comes in without contact."""

    async def during(service: Any, sim: Any) -> None:
        for a in sim.ids:
            sim.inject_fault(a, **SLOW_LINK)

    flight = await fly("paper-fig8-obstacles.yaml", flavour, during=during, command_retries=5)
    m = flight.metrics
    assert flight.result.reason == "arrived", flight.result.phases
    assert m is not None and m["collisions"] == 0, m["contacts"]
    assert flight.sim_collisions == []
    # judged from the ground truth: every aircraft within r_goal of its slot, in time
    assert all(t is not None and t < 15.0 for t in m["arrival_s"].values()), m["arrival_s"]
    assert m["min_separation_m"] >= flight.config.scenario.params.d_coll_u_m
    assert set(flight.result.phases.values()) == {Phase.HANDED_BACK}


async def test_follower_link_cut_others_reform_it_rejoins_its_failsafe_holds(fly: Any) -> None:
    """uav2's link cut for 5 s (vehicle time) mid-flight, then restored."""
    record: dict[str, Any] = {"modes_during_cut": set(), "others_phases": set()}

    async def during(service: Any, sim: Any) -> None:
        await wait_for(lambda: service.law is not None and service.t_s > 2.0)
        sim.cut_link("uav2")
        t_cut = service.t_s
        while service.t_s < t_cut + 5.0:
            truth = sim.truth()
            record["modes_during_cut"].add(truth.modes[truth.index("uav2")])
            record["others_phases"] |= {
                s.phase
                for s in service.slots
                if s.cfg.id != "uav2" and s.phase is not Phase.ARRIVED
            }
            if service.slots[1].phase is Phase.LOST:
                record["lost_seen"] = True
                # the re-formed graph: the law runs with uav2 inactive
                record["active_uav2"] = bool(service.law.state.active[1])
            await asyncio.sleep(0.02)
        sim.restore_link("uav2")
        record["t_restore"] = service.t_s

    flight = await fly("paper-fig7-formation.yaml", "px4", during=during)
    ev = [(e.kind, e.aircraft) for e in flight.service._events]
    assert (EventKind.LINK_LOST, "uav2") in ev and (EventKind.LINK_BACK, "uav2") in ev
    assert record.get("lost_seen") and record["active_uav2"] is False
    # meanwhile the others kept flying under the law
    assert Phase.FORMATION in record["others_phases"]
    assert Phase.LOST not in record["others_phases"]
    # its own failsafe took it (PX4 offboard loss -> Hold, COM_OBL_RC_ACT default)
    assert "LOITER" in record["modes_during_cut"], record["modes_during_cut"]
    fs = [e for e in flight.sim.events if e.aircraft == "uav2" and e.kind == "failsafe"]
    assert fs, [e for e in flight.sim.events if e.aircraft == "uav2"]
    # it rejoined: back in the formation after the restore, and reached its slot
    phases = [
        (e.t_s, e.detail)
        for e in flight.service._events
        if e.kind is EventKind.PHASE and e.aircraft == "uav2"
    ]
    assert any(t >= record["t_restore"] and d.endswith("->formation") for t, d in phases), phases
    assert flight.result.reason == "arrived"
    assert flight.service._arrived.all()
    assert flight.metrics is not None and flight.metrics["collisions"] == 0
    assert flight.sim_collisions == []


@pytest.mark.parametrize(("flavour", "guided"), [("px4", "OFFBOARD"), ("ardupilot", "GUIDED")])
async def test_guided_switch_with_every_ack_lost_is_confirmed_by_the_heartbeat(
    fly: Any, flavour: str, guided: str
) -> None:
    """Every COMMAND_ACK uav2 sends is lost; its commands still take effect. The heartbeat
    showing the mode confirms its switch to the guided interface, so it comes under the law
    within about a heartbeat period of the others (by the ACK alone it never would: the
    start-up failed after the retries, while a PX4 aircraft, released into OFFBOARD, flew
    the pre-switch stream outside the law). In PX4 the final loiter (DO_REPOSITION ->
    AUTO.LOITER) is confirmed the same way; ArduPlane loiters in GUIDED, where only the ACK
    can tell, so its ACKs are let through again for the hand-back."""
    record: dict[str, Any] = {}

    async def during(service: Any, sim: Any) -> None:
        sim.drop_outbound("uav2", "COMMAND_ACK")
        await wait_for(
            lambda: len(service.slots) > 1 and service.slots[1].phase is Phase.FORMATION, 30.0
        )
        record["t_in"] = service.t_s
        truth = sim.truth()
        record["mode"] = truth.modes[truth.index("uav2")]
        if flavour == "ardupilot":
            sim.drop_outbound("uav2")

    flight = await fly("paper-fig7-formation.yaml", flavour, during=during)
    st = flight.sim.stats("uav2")
    # its ACKs were lost (message intervals, the switch, in PX4 the loiter too; nothing else)
    assert st["out_dropped"] >= (3 if flavour == "px4" else 2), st
    assert record["mode"] == guided
    # the others came under the law at t = 0, uav2 at its first heartbeat after the switch
    # (1 Hz), not after the retries' 4 s (1 s timeout, 3 retries)
    assert record["t_in"] <= 1.5, record["t_in"]
    assert flight.result.reason == "arrived"
    assert set(flight.result.phases.values()) == {Phase.HANDED_BACK}
    assert flight.truth_modes["uav2"] == ("LOITER" if flavour == "px4" else "GUIDED")
    assert flight.metrics is not None and flight.metrics["collisions"] == 0


async def test_signed_flight_and_unsigned_impostor_ignored(
    fly: Any, tmp_path: Path, missions_dir: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.setenv("LTM_TEST_SIGNING_KEY", "a" * 64)
    data = yaml.safe_load((missions_dir / "paper-fig7-formation.yaml").read_text())
    data["link"] = {"signing": {"key_env": "LTM_TEST_SIGNING_KEY"}}
    path = tmp_path / "signed.yaml"
    path.write_text(yaml.safe_dump(data))
    record: dict[str, Any] = {"modes": set()}

    async def during(service: Any, sim: Any) -> None:
        await wait_for(lambda: service.law is not None and service.t_s > 1.0)
        port = int(sim.endpoints["uav1"].rsplit(":", 1)[1])
        loop = asyncio.get_running_loop()
        transport, _ = await loop.create_datagram_endpoint(
            asyncio.DatagramProtocol, remote_addr=("127.0.0.1", port)
        )
        enc = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)  # the GCS id, unsigned
        before = sim.stats("uav1")["bad_signature"]
        for k in range(20):  # RTL (AUTO main 4, sub 5) and disarm, as the GCS would
            transport.sendto(
                mavlink.MAVLink_command_long_message(
                    1, 1, mavlink.MAV_CMD_DO_SET_MODE, k, 1, 4, 5, 0, 0, 0, 0
                ).pack(enc)
            )
            await asyncio.sleep(0.01)
            truth = sim.truth()
            record["modes"].add(truth.modes[truth.index("uav1")])
        transport.close()
        record["rejected"] = sim.stats("uav1")["bad_signature"] - before

    flight = await fly(path, "px4", during=during)
    assert flight.result.reason == "arrived"  # the signed flight works
    assert flight.metrics is not None and flight.metrics["collisions"] == 0
    assert record["rejected"] >= 20  # every impostor command dropped for its missing signature
    assert record["modes"] == {"OFFBOARD"}, record["modes"]  # and none took effect


async def test_autopilot_leaving_offboard_by_itself_is_let_go_and_the_rest_fly_on(
    fly: Any, tmp_path: Path
) -> None:
    """uav2's setpoints stop reaching it (its inbound link cut, its telemetry still heard):
    PX4's offboard-loss failsafe takes it to Hold. The service sees the mode in its heartbeat,
    lets it go (phase external, out of the graph, no setpoints, never commanded back), and
    the others fly on to their slots."""
    record: dict[str, Any] = {"modes_after": []}

    async def during(service: Any, sim: Any) -> None:
        await wait_for(lambda: service.law is not None and service.t_s > 2.0)
        sim.link("uav2").fault_in.is_cut = True  # only what the service sends is lost
        await wait_for(lambda: service.slots[1].phase is Phase.EXTERNAL, timeout_s=20.0)
        record["t_external"] = service.t_s
        record["wall_external"] = time.time()  # the tlog's clock
        record["active_uav2"] = bool(service.law.state.active[1])
        sent = service.slots[1].proxy.link.stats.tx_messages
        record["tx_at_external"] = sent
        # the link heals: the service must not take the aircraft back (nor fight the mode)
        sim.link("uav2").fault_in.is_cut = False
        while True:
            truth = sim.truth()
            record["modes_after"].append(truth.modes[truth.index("uav2")])
            record["tx_now"] = service.slots[1].proxy.link.stats.tx_messages
            record["others"] = {s.phase for s in service.slots if s.cfg.id != "uav2"}
            await asyncio.sleep(0.05)

    flight = await fly("paper-fig7-formation.yaml", "px4", during=during, out_dir=tmp_path)
    svc = flight.service
    # what went to it after it was let go, by type, from the service's own tlog (the sent
    # frames, system 255): heartbeats and TIMESYNC only, never a setpoint or a command
    log = mavutil.mavlink_connection(str(tmp_path / "uav2.tlog"))
    after: dict[str, int] = {}
    while (m := log.recv_match()) is not None:
        if m.get_srcSystem() == 255 and m._timestamp > record["wall_external"]:
            after[m.get_type()] = after.get(m.get_type(), 0) + 1
    log.close()
    assert set(after) <= {"HEARTBEAT", "TIMESYNC"}, after
    assert after.get("HEARTBEAT", 0) >= 1  # (the log does cover that time)
    # ground truth: the simulator's failsafe took it, and it stayed in Hold to the end
    fs = [e for e in flight.sim.events if e.aircraft == "uav2" and e.kind == "failsafe"]
    assert fs, [e for e in flight.sim.events if e.aircraft == "uav2"]
    assert record["modes_after"] and set(record["modes_after"]) == {"LOITER"}
    assert flight.truth_modes["uav2"] == "LOITER"
    # the service: an event naming the mode, phase external to the end, out of the graph
    ev = [
        e
        for e in svc._events
        if e.kind is EventKind.PHASE and e.aircraft == "uav2" and "->external" in e.detail
    ]
    assert len(ev) == 1 and "LOITER" in ev[0].detail, ev
    assert flight.result.phases["uav2"] is Phase.EXTERNAL
    assert record["active_uav2"] is False
    # no more setpoints: only heartbeats (1 Hz vehicle: 3 Hz wall) and TIMESYNC (4 Hz wall)
    wall_s = (flight.result.t_s - record["t_external"]) / 3.0
    assert record["tx_now"] - record["tx_at_external"] <= 10.0 * wall_s + 5
    # the rest flew on to their slots and were handed back
    assert flight.result.reason == "arrived", flight.result
    others = {k: v for k, v in flight.result.phases.items() if k != "uav2"}
    assert set(others.values()) == {Phase.HANDED_BACK}, others
    assert flight.service._arrived[[0, 2, 3, 4]].all()
    assert flight.metrics is not None and flight.metrics["collisions"] == 0
    assert flight.sim_collisions == []


async def test_stop_with_an_aircraft_answering_nothing_ends_in_bounded_time(fly: Any) -> None:
    """A stop (what SIGTERM asks for) while uav2's link is cut both ways: the others are
    handed back at once, uav2's unacknowledged final action is given up after its retries
    (phase lost), and `run` returns within that bound instead of waiting on it."""
    loop = asyncio.get_running_loop()
    record: dict[str, float] = {}

    async def during(service: Any, sim: Any) -> None:
        await wait_for(lambda: service.law is not None and service.t_s > 2.0)
        sim.cut_link("uav2")
        record["t_stop"] = loop.time()
        service.request_stop("test stop")

    flight = await fly("paper-fig7-formation.yaml", "px4", during=during)
    elapsed = loop.time() - record["t_stop"]
    cfg = flight.config
    scale = cfg.time_scale or 1.0
    attempts_s = (1 + cfg.command_retries) * cfg.command_timeout_s / scale  # 1.33 s here
    assert flight.result.reason == "test stop"
    assert elapsed < attempts_s + 2.0, elapsed  # (the simulator's stop included)
    assert flight.result.phases["uav2"] is Phase.LOST
    others = {k: v for k, v in flight.result.phases.items() if k != "uav2"}
    assert set(others.values()) == {Phase.HANDED_BACK}, others
    assert {m for a, m in flight.truth_modes.items() if a != "uav2"} == {"LOITER"}
