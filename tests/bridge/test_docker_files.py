"""docker/: what can be checked without a Docker engine (there is none on the build machines).

The compose file parses; every file, command, port and mission it names exists and agrees
with the service's defaults; the Dockerfile's builder inputs build a wheel with both console
scripts; the image's entrypoint commands run here, in the venv; mosquitto accepts the
broker's configuration.
"""

from __future__ import annotations

import argparse
import asyncio
import re
import shutil
import socket
import subprocess
import sys
import time
import zipfile
from pathlib import Path
from typing import Any

import pytest
import yaml

from guidance.bridge import BrokerUrl
from guidance.bridge.config import DEFAULT_PORTS, DEFAULT_PREFIX
from guidance.mission import load_mission

ROOT = Path(__file__).parents[2]
DOCKER = ROOT / "docker"
MISSIONS_IN_IMAGE = "/opt/ltm-guidance/missions"
BIN = Path(sys.executable).parent


def interpolate(value: Any) -> Any:
    """Compose's ${VAR:-default} with nothing set (the defaults), and $$ -> $."""
    if isinstance(value, str):
        value = re.sub(r"\$\{(\w+):-([^}]*)\}", lambda m: m.group(2), value)
        assert not re.search(r"\$\{", value), f"variable without a default: {value}"
        return value.replace("$$", "$")
    if isinstance(value, list):
        return [interpolate(v) for v in value]
    if isinstance(value, dict):
        return {k: interpolate(v) for k, v in value.items()}
    return value


@pytest.fixture(scope="module")
def compose() -> dict[str, Any]:
    data = yaml.safe_load((DOCKER / "compose.yaml").read_text())
    assert isinstance(data, dict)
    return interpolate(data)  # type: ignore[no-any-return]


def dockerfile_lines() -> list[str]:
    text = (DOCKER / "Dockerfile").read_text().replace("\\\n", " ")
    return [ln.strip() for ln in text.splitlines() if ln.strip() and not ln.startswith("#")]


def mosquitto_listeners() -> dict[int, str]:
    listeners: dict[int, str] = {}
    port = None
    for line in (DOCKER / "mosquitto.conf").read_text().splitlines():
        words = line.split("#")[0].split()
        if words[:1] == ["listener"]:
            port = int(words[1])
            listeners[port] = "mqtt"
        elif words[:1] == ["protocol"] and port is not None:
            listeners[port] = words[1]
    return listeners


def test_services_profiles_and_default_profile(compose: dict[str, Any]) -> None:
    services = compose["services"]
    assert set(services) == {"broker", "sim", "guidance", "px4", "guidance-px4"}
    assert "profiles" not in services["broker"]  # always up
    assert services["sim"]["profiles"] == services["guidance"]["profiles"] == ["sim"]
    assert services["px4"]["profiles"] == services["guidance-px4"]["profiles"] == ["px4"]
    env = dict(
        ln.split("=", 1)
        for ln in (DOCKER / ".env").read_text().splitlines()
        if ln and not ln.startswith("#")
    )
    assert env["COMPOSE_PROFILES"] == "sim"
    assert services["broker"]["image"].startswith("eclipse-mosquitto:")
    for name in ("sim", "guidance", "guidance-px4"):
        assert services[name]["image"] == "ltm-guidance:latest"
        assert services[name]["build"]["dockerfile"] == "docker/Dockerfile"


def test_every_named_file_exists(compose: dict[str, Any]) -> None:
    named_volumes = set(compose.get("volumes", {}))
    for name, svc in compose["services"].items():
        build = svc.get("build")
        if build:
            context = (DOCKER / build["context"]).resolve()
            assert context == ROOT
            assert (context / build["dockerfile"]).is_file()
        for vol in svc.get("volumes", []):
            src = vol.split(":")[0]
            if src.startswith("."):
                assert (DOCKER / src).exists(), f"{name}: {src}"
            else:
                assert src in named_volumes, f"{name}: volume {src} not declared"
    conf = compose["services"]["broker"]["volumes"][0]
    assert conf == "./mosquitto.conf:/mosquitto/config/mosquitto.conf:ro"
    # what the Dockerfile copies exists; the missions land where the commands look
    for line in dockerfile_lines():
        if line.startswith("COPY") and "--from" not in line:
            *sources, _dest = line.split()[1:]
            for src in sources:
                assert (ROOT / src).exists(), src
    assert f"COPY missions {MISSIONS_IN_IMAGE}" in dockerfile_lines()


def _missions_named(command: list[str]) -> list[Path]:
    paths = [c for c in command if c.startswith(MISSIONS_IN_IMAGE)]
    return [ROOT / "missions" / Path(p).relative_to(MISSIONS_IN_IMAGE) for p in paths]


def test_commands_parse_and_agree(compose: dict[str, Any]) -> None:
    from guidance.fly import add_arguments
    from vehicle_sim.cli import build_parser

    services = compose["services"]
    scripts = tomllib_scripts()
    # the simulator: vehicle-sim's own parser accepts the command; its mission exists
    sim = services["sim"]
    assert sim["entrypoint"] == ["vehicle-sim"] and "vehicle-sim" in scripts
    sim_args = build_parser().parse_args(sim["command"])
    sim_mission = _missions_named(sim["command"])
    assert len(sim_mission) == 1 and sim_mission[0].is_file()
    listeners = mosquitto_listeners()
    published = {int(p.split(":")[0]): int(p.split(":")[1]) for p in services["broker"]["ports"]}
    assert set(published.values()) == set(listeners)
    for name, peer in (("guidance", "sim"), ("guidance-px4", "px4")):
        svc = services[name]
        assert svc["command"][0] == "fly"
        parser = argparse.ArgumentParser()
        add_arguments(parser)
        args = parser.parse_args(svc["command"][1:])
        # the service's MQTT URL is the broker service, on its MQTT listener (the default)
        url = BrokerUrl.parse(args.mqtt)
        assert url.host == "broker" and url.port == DEFAULT_PORTS["mqtt"]
        assert listeners[url.port] == "mqtt"
        assert svc["depends_on"]["broker"]["condition"] == "service_healthy"
        # it shares the simulator's network namespace, so the mission's loopback URLs work
        assert svc["network_mode"] == f"service:{peer}"
        mission_path = _missions_named(svc["command"])
        assert len(mission_path) == 1
        mission = load_mission(mission_path[0])
        for a in mission.aircraft:
            assert a.url.startswith("udpin://127.0.0.1:"), a.url
        if name == "guidance":
            assert mission_path == sim_mission
            assert args.speed == sim_args.speed  # one time factor for sim and service
            assert args.out == Path("/home/guidance/out")
    # the topic prefix named in the usage comment is the service's default
    assert f"-t '{DEFAULT_PREFIX}/#'" in (DOCKER / "compose.yaml").read_text()


def tomllib_scripts() -> dict[str, str]:
    import tomllib

    data = tomllib.loads((ROOT / "pyproject.toml").read_text())
    return dict(data["project"]["scripts"])


def test_dockerfile_shape() -> None:
    lines = dockerfile_lines()
    froms = [ln for ln in lines if ln.startswith("FROM")]
    assert len(froms) == 2 and all("-slim" in ln for ln in froms)
    assert froms[0].endswith("AS builder")
    runtime = lines[lines.index(froms[1]) :]
    assert any(ln.startswith("COPY --from=builder") for ln in runtime)
    assert any("pip install" in ln and ".whl" in ln for ln in runtime)
    users = [ln.split()[1] for ln in runtime if ln.startswith("USER")]
    assert users and users[-1] not in ("root", "0")
    assert any("useradd" in ln and users[-1] in ln for ln in runtime)
    assert 'ENTRYPOINT ["guidance"]' in runtime
    assert "guidance" in tomllib_scripts()


def test_builder_inputs_make_a_wheel_with_both_scripts(tmp_path: Path) -> None:
    """The builder stage's COPY lines, replayed into a directory, build the wheel."""
    src = tmp_path / "src"
    src.mkdir()
    builder = dockerfile_lines()
    builder = builder[: [i for i, ln in enumerate(builder) if ln.startswith("FROM")][1]]
    for line in builder:
        if line.startswith("COPY"):
            *sources, dest = line.split()[1:]
            for s in sources:
                target = src / (dest if dest not in ("./", ".") else s)
                if (ROOT / s).is_dir():
                    shutil.copytree(ROOT / s, target, ignore=shutil.ignore_patterns("__pycache__"))
                else:
                    shutil.copy(ROOT / s, src / s)
    out = tmp_path / "dist"
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", "-q", "--wheel-dir", str(out), "."],
        cwd=src,
        check=True,
        capture_output=True,
        timeout=120,
    )
    (wheel,) = out.glob("ltm_guidance-*.whl")
    with zipfile.ZipFile(wheel) as zf:
        names = set(zf.namelist())
        entry = next(n for n in names if n.endswith("entry_points.txt"))
        scripts = zf.read(entry).decode()
    assert "guidance = guidance.cli:main" in scripts
    assert "vehicle-sim = vehicle_sim.cli:main" in scripts
    for module in ("guidance/bridge/mqtt.py", "guidance/py.typed", "vehicle_sim/py.typed"):
        assert module in names


@pytest.mark.parametrize(
    "command",
    [["guidance", "--help"], ["guidance", "fly", "--help"], ["vehicle-sim", "--help"]],
)
def test_entrypoint_commands_run_outside_docker(command: list[str]) -> None:
    exe = BIN / command[0]
    assert exe.is_file(), f"{exe}: the console script is not installed"
    done = subprocess.run([str(exe), *command[1:]], capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "usage:" in done.stdout


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


@pytest.mark.broker
async def test_mosquitto_accepts_the_broker_config(tmp_path: Path) -> None:
    """docker/mosquitto.conf, with its ports and data folder moved here, runs mosquitto."""
    import aiomqtt

    exe = shutil.which("mosquitto") or "/usr/sbin/mosquitto"
    if not Path(exe).exists():
        pytest.skip("mosquitto is not installed (.ci/run installs it)")
    ports = {p: _free_port() for p in mosquitto_listeners()}
    text = (DOCKER / "mosquitto.conf").read_text()
    for p, free in ports.items():
        text = re.sub(rf"^listener {p}$", f"listener {free} 127.0.0.1", text, flags=re.M)
    text = text.replace("/mosquitto/data/", f"{tmp_path}/")
    text += "user root\n" if _is_root() else ""
    conf = tmp_path / "mosquitto.conf"
    conf.write_text(text)
    proc = subprocess.Popen([exe, "-c", str(conf)], stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    try:
        mqtt_port = ports[1883]
        deadline = time.monotonic() + 5.0
        while True:
            assert proc.poll() is None, proc.stderr.read() if proc.stderr else ""
            try:
                async with aiomqtt.Client("127.0.0.1", mqtt_port, timeout=2.0) as c:
                    await c.publish(f"{DEFAULT_PREFIX}/status", b"{}", qos=1)
                break
            except aiomqtt.MqttError:
                assert time.monotonic() < deadline
                await asyncio.sleep(0.05)
        with socket.create_connection(("127.0.0.1", ports[9001]), timeout=2.0):
            pass  # the websockets listener is up too
    finally:
        proc.terminate()
        proc.wait(5.0)
        for stream in (proc.stdout, proc.stderr):
            if stream is not None:
                stream.close()


def _is_root() -> bool:
    import os

    return os.geteuid() == 0


@pytest.mark.broker
@pytest.mark.slow
async def test_the_compose_commands_fly_outside_docker(tmp_path: Path, broker, subscriber) -> None:  # type: ignore[no-untyped-def]
    """The sim and guidance services' commands, run here as they would run in the image
    (the mission's MAVLink ports moved to free ones, the broker host to this one, speed 2)."""
    compose = interpolate(yaml.safe_load((DOCKER / "compose.yaml").read_text()))
    services = compose["services"]
    (mission_src,) = _missions_named(services["sim"]["command"])
    data = yaml.safe_load(mission_src.read_text())
    for a in data["aircraft"]:
        a["url"] = f"udpin://127.0.0.1:{_free_port()}"
    mission = tmp_path / mission_src.name
    mission.write_text(yaml.safe_dump(data, sort_keys=False))

    def adapt(command: list[str]) -> list[str]:
        out = []
        for c in command:
            if c.startswith(MISSIONS_IN_IMAGE):
                c = str(mission)
            elif c == "mqtt://broker:1883":
                c = broker.url
            elif c == "/home/guidance/out":
                c = str(tmp_path / "out")
            out.append(c)
        i = out.index("--speed")
        # 2x: at 3x and more the standalone pair loses OFFBOARD right after entry in some
        # runs (the sim's offboard-loss failsafe: a setpoint gap after the mode switch)
        out[i + 1] = "2"
        return out

    sim_cmd = [str(BIN / "vehicle-sim"), *adapt(services["sim"]["command"])]
    fly_cmd = [str(BIN / "guidance"), *adapt(services["guidance"]["command"])]
    topics = [f"{DEFAULT_PREFIX}/{t}" for t in ("events", "metrics", "state")]
    async with subscriber(broker, topics) as sub:
        sim_log = (tmp_path / "sim.log").open("wb")  # a pipe nobody reads would stall it
        sim = await asyncio.create_subprocess_exec(*sim_cmd, stdout=sim_log, stderr=sim_log)
        try:
            fly = await asyncio.create_subprocess_exec(
                *fly_cmd, stdout=asyncio.subprocess.PIPE, stderr=asyncio.subprocess.PIPE
            )
            out, err = await asyncio.wait_for(fly.communicate(), 90)
        finally:
            sim.terminate()
            await sim.wait()
            sim_log.close()
        # 0: every aircraft arrived at its slot
        assert fly.returncode == 0, (fly.returncode, out.decode(), err.decode()[-2000:])
        await sub.wait_for(lambda: sub.on("metrics") and sub.on("state"), 5.0)
    assert b"flight ended: arrived" in out
    assert (tmp_path / "out" / "metrics.json").is_file()
    kinds = [e["kind"] for e in sub.on("events")]
    assert "mission_end" in kinds and kinds.count("phase") >= 10
    assert sub.on("metrics")[-1]["mission"] == data["name"]
