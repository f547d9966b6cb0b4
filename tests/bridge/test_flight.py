"""Flights against vehicle_sim with the MQTT bridge on (`guidance.fly.fly`, real broker).

Ground truth comes from the in-process simulator (`SimServer.truth()`): modes and
positions as the simulated autopilots have them, not as the service believes.
"""

from __future__ import annotations

import asyncio
import json
import math
import signal
import time
import uuid
from pathlib import Path
from typing import Any

import aiomqtt
import numpy as np
import pytest
import yaml

from guidance.bridge.schema import AckMessage, EventMessage, MetricsMessage, StateMessage
from guidance.events import EventKind, OperatorCommand

pytestmark = [pytest.mark.broker, pytest.mark.slow]

ROOT = Path(__file__).parents[2]
FIG8 = ROOT / "missions" / "paper-fig8-obstacles.yaml"
SPEED = 5.0  # simulated seconds per wall second


def mission_with_bridge(
    tmp: Path, url: str, prefix: str, rate_hz: float, target: list[float] | None = None
) -> Path:
    data = yaml.safe_load(FIG8.read_text())
    if target is not None:
        data["target"] = target
    data["bridge"] = {"mqtt": {"url": url, "topic_prefix": prefix, "state_rate_hz": rate_hz}}
    path = tmp / "mission.yaml"
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path


class Flight:
    """`fly()` in a task, with the service and simulator captured when they start."""

    def __init__(self, mission: Path, out: Path, **kw: Any) -> None:
        from guidance.fly import fly

        self.service: Any = None
        self.sim: Any = None
        self.started = asyncio.Event()

        def on_started(service: Any, sim: Any) -> None:
            self.service, self.sim = service, sim
            self.started.set()

        self.task = asyncio.create_task(
            fly(
                mission,
                sim=True,
                speed=SPEED,
                out_dir=out,
                live=False,
                handle_signals=False,
                on_started=on_started,
                **kw,
            )
        )

    async def wait_until(self, pred: Any, timeout: float, what: str) -> None:
        deadline = time.monotonic() + timeout
        while not pred():
            if self.task.done():
                self.task.result()
                raise AssertionError(f"flight ended before {what}")
            assert time.monotonic() < deadline, f"timed out waiting for {what}"
            await asyncio.sleep(0.02)

    def phases(self) -> list[str]:
        return [s.phase.value for s in self.service.slots]


async def send(op: aiomqtt.Client, prefix: str, cid: str, command: str, **args: object) -> None:
    body = {"schema_version": 1, "command_id": cid, "command": command, **args}
    await op.publish(f"{prefix}/cmd", json.dumps(body).encode(), qos=1)


def acks(sub: Any, cid: str) -> list[AckMessage]:
    return [m for m in map(AckMessage.model_validate, sub.on("ack")) if m.command_id == cid]


# (issue 4: once in five runs this ended 'leader_lost': the pause came after the leader had
# reached its slot, it was left in OFFBOARD without setpoints, PX4's offboard-loss failsafe
# took it to Hold and the service let it go; see tests/service/test_flight_commands.py)
async def test_flight_with_bridge_state_events_commands_metrics(
    broker, tmp_path, subscriber
) -> None:
    prefix = f"t{uuid.uuid4().hex[:8]}/fig8"
    mission = mission_with_bridge(tmp_path, broker.url, prefix, rate_hz=10.0)
    topics = [f"{prefix}/{t}" for t in ("state", "events", "metrics", "status", "cmd/ack")]
    async with subscriber(broker, topics) as sub, aiomqtt.Client("127.0.0.1", broker.port) as op:
        flight = Flight(mission, tmp_path / "out", max_duration_s=400.0)
        await flight.wait_until(
            lambda: flight.service is not None and "formation" in flight.phases(), 20, "formation"
        )
        svc, sim = flight.service, flight.sim
        # --- state at the configured rate, over a 1.5 s window in flight
        t0 = time.monotonic()
        await asyncio.sleep(1.5)
        window = [r for r in sub.received if r.topic.endswith("/state") and r.t >= t0]
        assert 11 <= len(window) <= 19, len(window)  # 10 Hz +- 25 %
        state = StateMessage.model_validate(window[-1].body)
        assert [a.id for a in state.aircraft] == list(svc.scenario.ids)
        truth = sim.truth()
        for a in state.aircraft:  # the state is the fleet as flown (within 0.3 s of flight)
            k = truth.index(a.id)
            assert a.x_m is not None and a.y_m is not None
            assert math.hypot(a.x_m - truth.q[k, 0], a.y_m - truth.q[k, 1]) < 0.3 * SPEED * 7.0

        # --- pause: every aircraft loiters (the simulated autopilots' modes)
        await send(op, prefix, "op-pause", "pause")
        await sub.wait_for(lambda: acks(sub, "op-pause"), 5.0)
        ack = acks(sub, "op-pause")[0]
        assert ack.accepted and ack.stage == "service", ack
        await flight.wait_until(
            lambda: all(m in ("AUTO.LOITER", "LOITER") for m in sim.truth().modes), 5, "loiter"
        )
        assert set(flight.phases()) <= {"paused", "arrived"}

        # --- resume: back under the law (OFFBOARD for PX4)
        await send(op, prefix, "op-resume", "resume")
        await sub.wait_for(lambda: acks(sub, "op-resume"), 5.0)
        assert acks(sub, "op-resume")[0].accepted
        await flight.wait_until(
            lambda: "OFFBOARD" in sim.truth().modes and "formation" in flight.phases(),
            8,
            "formation after resume",
        )

        # --- set_target: the formation turns to the new target (behind it: south-west)
        lead = svc.scenario.ids[svc.formation.leader]
        new_target = (-30.0, -30.0)
        k = sim.truth().index(lead)
        d_before = math.dist(sim.truth().q[k], new_target)
        await send(op, prefix, "op-target", "set_target", x_m=new_target[0], y_m=new_target[1])
        await sub.wait_for(lambda: acks(sub, "op-target"), 5.0)
        assert acks(sub, "op-target")[0].accepted
        assert np.allclose(svc.formation.target, new_target)
        await asyncio.sleep(3.0)  # 15 s of flight
        d_after = math.dist(sim.truth().q[k], new_target)
        assert d_after < d_before - 10.0, (d_before, d_after)

        # --- a malformed command during the flight is refused and does not reach it
        ticks = svc.tick_no
        await op.publish(f"{prefix}/cmd", b'{"schema_version": 1, "command": "pause"}', qos=1)
        await sub.wait_for(lambda: any(not a["accepted"] for a in sub.on("ack")), 5.0)
        assert not svc._paused
        await asyncio.sleep(0.3)
        assert svc.tick_no > ticks

        await send(op, prefix, "op-abort", "abort")
        outcome = await asyncio.wait_for(flight.task, 60)
        await sub.wait_for(lambda: sub.on("metrics"), 5.0)
        await sub.wait_for(
            lambda: len(sub.on("events")) >= len(svc._events), 5.0
        )  # the last events
    # --- every event of the service, in order, QoS 1, once (by seq)
    got = [EventMessage.model_validate(b) for b in sub.on("events")]
    first = {e.seq: e for e in reversed(got)}
    seen = [first[s] for s in sorted(first)]
    assert [(e.kind.value, e.aircraft, e.detail) for e in seen] == [
        (e.kind.value, e.aircraft, e.detail) for e in svc._events
    ]
    phase_changes = [e for e in seen if e.kind == "phase"]
    assert len(phase_changes) >= 5 * 3  # connecting->entering->formation->... per aircraft
    assert any(e.kind == "command" and "pause op-pause" in e.detail for e in seen)
    assert any(e.kind == "mission_end" for e in seen)
    # --- the final metrics, retained, as written to metrics.json
    metrics = MetricsMessage.model_validate(sub.on("metrics")[-1])
    assert outcome.metrics is not None
    assert metrics.metrics == json.loads(
        json.dumps(outcome.metrics, allow_nan=True)
        .replace("NaN", "null")
        .replace("Infinity", "null")
    )
    assert metrics.mission == "paper-fig8-obstacles"
    assert outcome.result.reason == "aborted"


# (issue 4: once in a full-suite run of six the tick rate during the outage was 73 % of
# nominal. Load, not a stall: in asyncio debug mode no callback took 25 ms or more during
# an outage, and 11 of 11 runs passed since, the bridge connecting in an executor thread)
async def test_broker_killed_mid_flight(own_broker, tmp_path, subscriber) -> None:
    if own_broker.kind != "mosquitto":
        pytest.skip("amqtt keeps no subscriber sessions across a restart; needs mosquitto")
    prefix = f"t{uuid.uuid4().hex[:8]}/fig8"
    # a far target: the flight lasts the whole test (no arrival in between)
    mission = mission_with_bridge(tmp_path, own_broker.url, prefix, 5.0, target=[300.0, 300.0])
    async with subscriber(own_broker, [f"{prefix}/events"], persistent=True) as sub:
        await asyncio.sleep(1.2)  # the broker's autosave records the persistent session
        commands: asyncio.Queue[OperatorCommand] = asyncio.Queue()
        flight = Flight(mission, tmp_path / "out", max_duration_s=120.0, commands=commands)
        await flight.wait_until(
            lambda: flight.service is not None and "formation" in flight.phases(), 20, "formation"
        )
        svc = flight.service

        async def tick_rate(seconds: float) -> float:
            n0, t0 = svc.tick_no, time.monotonic()
            await asyncio.sleep(seconds)
            return (svc.tick_no - n0) / (time.monotonic() - t0)

        before = await tick_rate(1.5)
        missed0 = svc.stats.missed
        # (the broker is stopped and started in a thread: the test shares the service's loop)
        await asyncio.to_thread(own_broker.stop, signal.SIGTERM)  # SIGTERM: sessions kept
        n_before = len(svc._events)

        async def operator_commands() -> None:
            # events (and acks) while the broker is away: commands from another front end
            # on the service's queue; obstacles far off the route leave the flight as it was
            for k in range(5):
                commands.put_nowait(
                    OperatorCommand(
                        f"far-{k}",
                        "add_obstacle",
                        {"id": f"far{k}", "x_m": 900.0, "y_m": 900.0 + k, "radius_m": 1.0},
                    )
                )
                await asyncio.sleep(0.15)

        during, _ = await asyncio.gather(tick_rate(1.5), operator_commands())
        gap_events = len(svc._events) - n_before
        assert not flight_bridge(svc).stats().connected
        await asyncio.to_thread(own_broker.start)
        after = await tick_rate(1.5)
        assert not flight.task.done()
        missed1 = svc.stats.missed
        svc.request_stop("test done")
        await asyncio.wait_for(flight.task, 60)
        await sub.wait_for(lambda: len({b["seq"] for b in sub.on("events")}) >= len(svc._events))
    # the flight did not notice: it ticked on (20 Hz of vehicle time x SPEED) while the broker
    # was away and after it came back; a loop blocked by a connect attempt for more than half
    # of a 1.5 s window fails this. (Within 25 % of the rate failed once in a full-suite run
    # on the shared 2-core machine: 93, 81 and 74 of 100 ticks/s, falling through the whole
    # test, the first window included, as under load; alone, 6 runs gave 91-100 in every
    # window and 1-6 missed ticks.)
    expected = svc.scenario.control_rate_hz * SPEED
    for rate in (before, during, after):
        assert 0.5 * expected < rate < 1.25 * expected, (before, during, after)
    # (missed ticks are in the rates; on this shared 2-core machine a 10 ms hiccup from any
    # process costs one, so they are not asserted to be zero)
    assert missed1 - missed0 < 0.5 * expected * 4.5, (missed0, missed1)  # as the rates
    # every QoS 1 event, including those raised while the broker was down, in order
    got = [EventMessage.model_validate(b) for b in sub.on("events")]
    first = list(dict.fromkeys(e.seq for e in got))
    assert first == list(range(1, len(svc._events) + 1))
    by_seq = {e.seq: e for e in got}
    assert [(by_seq[s].kind.value, by_seq[s].detail) for s in first] == [
        (e.kind.value, e.detail) for e in svc._events
    ]
    assert gap_events >= 5
    gap = [e for e in svc._events if e.kind is EventKind.COMMAND and "far-" in e.detail]
    assert len(gap) == 5


def flight_bridge(service: Any) -> Any:
    from guidance.bridge import MqttBridge

    (bridge,) = [o for o in service.observers if isinstance(o, MqttBridge)]
    return bridge


async def test_fly_with_a_wrong_password_stops_at_start(
    tmp_path, broker_class, monkeypatch
) -> None:
    if broker_class.kind_available() != "mosquitto":
        pytest.skip("password files are mosquitto's (mosquitto_passwd)")
    from guidance.bridge import BrokerAuthError
    from guidance.fly import fly

    b = broker_class(tmp_path / "auth", passwords={"gcs": "right"})
    b.start()
    try:
        data = yaml.safe_load(FIG8.read_text())
        data["bridge"] = {
            "mqtt": {"url": b.url, "username": "gcs", "password_env": "LTM_TEST_MQTT_PW"}
        }
        path = tmp_path / "mission.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        monkeypatch.setenv("LTM_TEST_MQTT_PW", "wrong")
        t0 = time.monotonic()
        with pytest.raises(BrokerAuthError) as err:
            await fly(path, sim=True, speed=SPEED, live=False, handle_signals=False)
        assert time.monotonic() - t0 < 10.0
        assert b.url in str(err.value)
    finally:
        b.stop()


def test_guidance_fly_cli_wrong_password_exit_2(tmp_path, broker_class) -> None:
    """The same through the console script: one line naming the broker, exit status 2."""
    import os
    import subprocess
    import sys

    if broker_class.kind_available() != "mosquitto":
        pytest.skip("password files are mosquitto's (mosquitto_passwd)")
    b = broker_class(tmp_path / "auth", passwords={"gcs": "right"})
    b.start()
    try:
        data = yaml.safe_load(FIG8.read_text())
        data["bridge"] = {
            "mqtt": {"url": b.url, "username": "gcs", "password_env": "LTM_TEST_MQTT_PW"}
        }
        path = tmp_path / "mission.yaml"
        path.write_text(yaml.safe_dump(data, sort_keys=False))
        exe = Path(sys.executable).parent / "guidance"
        done = subprocess.run(
            [str(exe), "fly", str(path), "--sim", "--no-live", "--speed", str(SPEED)],
            capture_output=True,
            text=True,
            timeout=60,
            env={**os.environ, "LTM_TEST_MQTT_PW": "wrong"},
        )
    finally:
        b.stop()
    assert done.returncode == 2, (done.returncode, done.stderr[-2000:])
    assert b.url in done.stderr and "refused" in done.stderr
    assert "Traceback" not in done.stderr
