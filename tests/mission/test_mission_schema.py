"""Mission files: the schema refuses every kind of bad file with one precise message, and a good
file becomes the core's Scenario with the right conversions."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from guidance.core.params import G0, LawParams, Method, NavMode, Plant
from guidance.errors import MissionError
from guidance.mission import Mission, load_mission, mission_from_dict

REPO = Path(__file__).resolve().parents[2]
REFERENCE = REPO / "missions" / "paper-fig8-obstacles.yaml"


def variant(tmp_path: Path, old: str, new: str, name: str = "bad.yaml") -> Path:
    """The reference mission with one snippet replaced (the snippet must exist)."""
    text = REFERENCE.read_text(encoding="utf-8")
    assert old in text, old
    path = tmp_path / name
    path.write_text(text.replace(old, new, 1), encoding="utf-8")
    return path


def refused(path: Path) -> MissionError:
    with pytest.raises(MissionError) as info:
        load_mission(path)
    err = info.value
    assert str(path) in str(err)
    assert "\n" not in str(err)  # one message, one line
    return err


def line_of(path: Path, snippet: str) -> int:
    for k, line in enumerate(path.read_text(encoding="utf-8").splitlines(), start=1):
        if snippet in line:
            return k
    raise AssertionError(snippet)


# --- the bad-file cases ----------------------------------------------------------------


def test_yaml_syntax_error_names_file_and_line(tmp_path: Path) -> None:
    path = variant(tmp_path, "target: [15.0, 15.0]", "target: [15.0, 15.0")
    err = refused(path)
    assert err.field == ""
    assert "valid YAML" in err.expected
    # the parser notices at the next line's ':'; the message points there, near the error
    assert err.line is not None and abs(err.line - line_of(path, "target:")) <= 3
    assert str(err).startswith(f"{path}:{err.line}: ")


def test_unknown_key_is_named_with_its_path_and_the_allowed_keys(tmp_path: Path) -> None:
    path = variant(tmp_path, "  leader: uav5\n", "  leader: uav5\n  colour: red\n")
    err = refused(path)
    assert err.field == "formation.colour"
    assert "leader, offsets, neighbours" in err.expected
    assert err.line == line_of(path, "colour: red")


def test_misspelt_key_is_reported_before_the_missing_one(tmp_path: Path) -> None:
    path = variant(
        tmp_path, "uav5: {x: 0.0, y: 0.0, heading_deg", "uav5: {x: 0.0, yy: 0.0, heading_deg"
    )
    err = refused(path)
    assert err.field == "sim.start.uav5.yy"


def test_wrong_type_string_for_number(tmp_path: Path) -> None:
    path = variant(tmp_path, "radius: 1.2}", "radius: big}")
    err = refused(path)
    assert err.field == "obstacles[2].radius"
    assert "number" in err.expected and "'big'" in err.expected
    assert err.line == line_of(path, "radius: big")


def test_wrong_type_quoted_integer_is_not_coerced(tmp_path: Path) -> None:
    err = refused(variant(tmp_path, "system_id: 3,", 'system_id: "3",'))
    assert err.field == "aircraft[2].system_id"
    assert "integer" in err.expected


def test_out_of_range_system_id(tmp_path: Path) -> None:
    err = refused(variant(tmp_path, "system_id: 5,", "system_id: 300,"))
    assert err.field == "aircraft[4].system_id"
    assert "254" in err.expected and "300" in err.expected


@pytest.mark.parametrize(
    ("old", "new", "field"),
    [
        ("n_max_g: 10.0", "n_max_g: -1", "limits.n_max_g"),
        ("control_rate_hz: 20", "control_rate_hz: 0", "control_rate_hz"),
        ("radius: 1.0}", "radius: .nan}", "obstacles[0].radius"),
        ("v_min_m_s: 1.0", "v_min_m_s: 8.0", "limits.v_min_m_s"),
        ("a_t_max_m_s2: 5.0", "a_t_max_m_s2: 5.0\n  speed_tau_s: -0.1", "limits.speed_tau_s"),
        ("physics_dt_s: 0.01", "physics_dt_s: 0.1", "sim.physics_dt_s"),
        (
            "heading_deg: 45.0, speed_m_s: 2.5}\n  #",
            "heading_deg: 400.0, speed_m_s: 2.5}\n  #",
            "sim.start.uav5.heading_deg",
        ),
        (
            "uav1: {x: -0.5, y: 2.5, heading_deg: 45.0, speed_m_s: 2.5}",
            "uav1: {x: -0.5, y: 2.5, heading_deg: 45.0, speed_m_s: 9.5}",
            "sim.start.uav1.speed_m_s",
        ),
    ],
)
def test_out_of_range_values(tmp_path: Path, old: str, new: str, field: str) -> None:
    assert refused(variant(tmp_path, old, new)).field == field


def test_offsets_for_an_aircraft_that_does_not_exist(tmp_path: Path) -> None:
    path = variant(
        tmp_path, "    uav4: [-3.0, -1.5]\n", "    uav4: [-3.0, -1.5]\n    uav7: [1.0, 1.0]\n"
    )
    err = refused(path)
    assert err.field == "formation.offsets.uav7"
    assert "uav7" in err.expected and "uav1, uav2, uav3, uav4, uav5" in err.expected
    assert err.line == line_of(path, "uav7: [1.0, 1.0]")
    assert str(err).startswith(f"{path}:{err.line}: formation.offsets.uav7: ")


def test_disconnected_graph(tmp_path: Path) -> None:
    # uav2 and uav4 listen only to each other: neither reaches the leader uav5
    path = variant(tmp_path, "    uav2: [uav5]\n", "    uav2: [uav4]\n")
    path.write_text(
        path.read_text(encoding="utf-8").replace("    uav4: [uav5]\n", "    uav4: [uav2]\n"),
        encoding="utf-8",
    )
    err = refused(path)
    assert err.field == "formation.neighbours"
    assert "uav2, uav4 cannot" in err.expected
    assert "connected" in err.expected


def test_chain_through_a_follower_is_connected(tmp_path: Path) -> None:
    # uav2 listens to uav4 only, uav4 to the leader: uav2 reaches uav5 through uav4
    mission = load_mission(variant(tmp_path, "    uav2: [uav5]\n", "    uav2: [uav4]\n"))
    adj = mission.to_scenario().formation.adjacency
    assert adj[1].tolist() == [0, 0, 0, 1, 0]


# --- references between sections ----------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "field", "words"),
    [
        ("  leader: uav5", "  leader: uav1", "formation.leader", "role leader"),
        ("  leader: uav5", "  leader: uav9", "formation.leader", "uav9"),
        (
            "    uav3: [uav2, uav5]",
            "    uav3: [uav2, uav9]",
            "formation.neighbours.uav3[1]",
            "uav9",
        ),
        (
            "    uav3: [uav2, uav5]",
            "    uav3: [uav3, uav5]",
            "formation.neighbours.uav3[0]",
            "itself",
        ),
        (
            "    uav3: [uav2, uav5]",
            "    uav3: [uav5, uav5]",
            "formation.neighbours.uav3[1]",
            "once",
        ),
        ("    uav5: []", "    uav5: [uav1]", "formation.neighbours.uav5", "listens to no one"),
        ("    uav5: []", "    uav5: []\n    uav8: [uav5]", "formation.neighbours.uav8", "uav8"),
        ("    uav3: [-3.0, 1.5]\n", "", "formation.offsets", "uav3 has none"),
        (
            "    uav4: [-3.0, -1.5]\n",
            "    uav4: [-3.0, -1.5]\n    uav5: [1.0, 0.0]\n",
            "formation.offsets.uav5",
            "leader",
        ),
        ("system_id: 4,", "system_id: 2,", "aircraft[3].system_id", "uav2"),
        ("{id: uav4, role: follower", "{id: uav1, role: follower", "aircraft[3].id", "repeats"),
        ("{id: uav1, role: follower", "{id: uav1, role: leader", "aircraft", "exactly one"),
        ("{id: o2,", "{id: o1,", "obstacles[1].id", "repeats"),
        (
            "extra_obstacles: []",
            "extra_obstacles: [{id: o3, centre: [1, 1], radius: 1}]",
            "sim.extra_obstacles[0].id",
            "repeats",
        ),
        (
            "    uav5: {x: 0.0, y: 0.0, heading_deg: 45.0, speed_m_s: 2.5}\n",
            "",
            "sim.start",
            "missing uav5",
        ),
        ("    uav5: {x: 0.0, y: 0.0,", "    uav6: {x: 0.0, y: 0.0,", "sim.start.uav6", "uav6"),
        (
            'url: "udpin://127.0.0.1:14540"',
            'url: "udpin://127.0.0.1:99999"',
            "aircraft[0].url",
            "port",
        ),
        ('url: "udpin://127.0.0.1:14540"', 'url: "carrier-pigeon"', "aircraft[0].url", "accepted"),
        ("id: uav2, role", "id: uav 2, role", "aircraft[1].id", "pattern"),
        ("method: ltm-apf", "method: magic", "method", "ltm-apf"),
        ("plant: fw", "plant: heli", "plant", "di"),
        ("navigation: moving", "navigation: sideways", "navigation", "static"),
        ("autopilot: px4}", "autopilot: inav}", "aircraft[0].autopilot", "ardupilot"),
        ("version: 1", "version: 2", "version", "1"),
    ],
)
def test_dangling_and_inconsistent_references(
    tmp_path: Path, old: str, new: str, field: str, words: str
) -> None:
    err = refused(variant(tmp_path, old, new))
    assert err.field == field
    assert words in err.expected


@pytest.mark.parametrize(
    ("new", "field", "words"),
    [
        ("  deltaa: 0.45\n", "params.deltaa", "LawParams"),
        ("  c0_m: 0\n", "params.c0_m", "> 0"),
        ("  c0_m: fast\n", "params.c0_m", "number"),
        ("  k_p: [0.3, 0.5]\n", "params.k_p", "3 numbers"),
        ("  k_p_boost: [1.5, 0.5, 1.2]\n", "params.k_p_boost", "> 1"),
        ("  k_p: [0.3, x, 0.1]\n", "params.k_p[1]", "number"),
        ("  ltm_normalize: 1\n", "params.ltm_normalize", "true or false"),
        ("  nav_mode: static\n", "params.nav_mode", "navigation"),
        ("  rho0_m: 10.0\n", "params", "detection range"),
        ("  delta: -0.45\n", "params.delta", ">= 0"),
    ],
)
def test_params_are_checked_against_lawparams(
    tmp_path: Path, new: str, field: str, words: str
) -> None:
    params = "  delta: 0.45\n  k_p: [0.3, 0.5, 0.1]\n"
    err = refused(variant(tmp_path, params, new))
    assert err.field == field
    assert words in err.expected


def test_duplicate_key_is_refused(tmp_path: Path) -> None:
    path = variant(tmp_path, "  delta: 0.45\n", "  delta: 0.45\n  delta: 0.5\n")
    err = refused(path)
    assert "duplicate key 'delta'" in err.expected
    assert err.line == line_of(path, "delta: 0.5")


@pytest.mark.parametrize(
    ("text", "words"),
    [("", "empty"), ("- a\n- b\n", "mapping"), ("just text\n", "mapping")],
)
def test_not_a_mission(tmp_path: Path, text: str, words: str) -> None:
    path = tmp_path / "m.yaml"
    path.write_text(text, encoding="utf-8")
    assert words in refused(path).expected


def test_missing_file(tmp_path: Path) -> None:
    path = tmp_path / "nope.yaml"
    err = refused(path)
    assert "readable" in err.expected


def test_binary_file(tmp_path: Path) -> None:
    path = tmp_path / "m.yaml"
    path.write_bytes(b"\xff\xfe\x00garbage")
    assert "UTF-8" in refused(path).expected


def test_bridge_section(tmp_path: Path) -> None:
    good = "\nbridge: {mqtt: {url: 'mqtt://127.0.0.1:1883', state_rate_hz: 2}}\n"
    m = load_mission(variant(tmp_path, "duration_s: 40.0\n", "duration_s: 40.0" + good))
    assert m.bridge.mqtt is not None and m.bridge.mqtt.topic_prefix == "ltm-guidance"
    assert m.bridge.mqtt.state_rate_hz == 2.0
    for bad, field in [
        ("{mqtt: {url: 'http://broker'}}", "bridge.mqtt.url"),
        ("{mqtt: {url: 'mqtt://user:pw@broker'}}", "bridge.mqtt.url"),
        ("{mqtt: {url: 'mqtt://b', topic_prefix: 'a/#'}}", "bridge.mqtt.topic_prefix"),
        ("{mqtt: {url: 'mqtt://b', qos: 2}}", "bridge.mqtt.qos"),
    ]:
        path = variant(tmp_path, "duration_s: 40.0\n", f"duration_s: 40.0\nbridge: {bad}\n")
        assert refused(path).field == field, bad


def test_signing_needs_exactly_one_source(tmp_path: Path) -> None:
    extra = "\nlink: {signing: {key_env: KEY, key_file: /tmp/k}}\n"
    err = refused(variant(tmp_path, "duration_s: 40.0\n", "duration_s: 40.0" + extra))
    assert err.field == "link.signing"
    ok = variant(
        tmp_path, "duration_s: 40.0\n", "duration_s: 40.0\nlink: {signing: {key_env: K}}\n"
    )
    mission = load_mission(ok)
    assert mission.link.signing is not None and mission.link.signing.key_env == "K"


# --- the good file and its conversion ------------------------------------------------------------


def test_reference_mission_loads_with_defaults_for_optional_sections() -> None:
    m = load_mission(REFERENCE)
    assert m.name == "paper-fig8-obstacles"
    assert m.ids == ("uav1", "uav2", "uav3", "uav4", "uav5")
    assert m.link.heartbeat_timeout_s == 3.0 and m.link.command_retries == 3
    assert m.link.signing is None
    assert m.on_leader_lost == "new_leader" and m.final_action == "loiter"
    assert m.takeoff.enabled is False and m.takeoff.altitude_m == 50.0
    assert m.bridge.mqtt is None
    assert m.sim.start_frozen is True and m.sim.start_on_ground is False
    assert m.sim.telemetry_rate_hz == 50.0 and m.sim.range_sensor.enabled is False
    assert m.aircraft_by_id("uav5").connection.port == 14544
    assert m.obstacle_ids() == ["o1", "o2", "o3"]


def test_the_autopilot_response_reaches_the_law_the_prediction_and_the_airframe(
    tmp_path: Path,
) -> None:
    # limits.heading_tau_s / speed_tau_s: what the law's setpoint lead and the prediction of
    # each sample assume, offline and in the service, and what the offline airframe flies
    from guidance.service import Law, ServiceConfig
    from guidance.simulate import airframe_limits, make_law

    path = variant(
        tmp_path, "a_t_max_m_s2: 5.0", "a_t_max_m_s2: 5.0\n  heading_tau_s: 0.3\n  speed_tau_s: 0.4"
    )
    m = load_mission(path)
    sc = m.to_scenario()
    assert (sc.limits.tau_heading_s, sc.limits.tau_speed_s) == (0.3, 0.4)
    af = airframe_limits(sc)
    assert (af.tau_heading_s, af.tau_speed_s) == (0.3, 0.4)
    law = make_law(sc)
    assert (law.tau_heading_s, law.tau_speed_s) == (0.3, 0.4)
    cfg = ServiceConfig.from_mission(m)
    online = Law(cfg, cfg.scenario.formation, sc.start.q, 0.0).impl
    assert (online.tau_heading_s, online.tau_speed_s) == (0.3, 0.4)
    # the default: the bundled simulator's airframe
    default = load_mission(REFERENCE).to_scenario().limits
    assert (default.tau_heading_s, default.tau_speed_s) == (0.05, 0.05)


def test_to_scenario_converts_headings_limits_and_graph() -> None:
    sc = load_mission(REFERENCE).to_scenario()
    assert sc.ids == ("uav1", "uav2", "uav3", "uav4", "uav5")
    assert sc.formation.leader == 4
    # paper's A (spec section 4), a_ij = 1: i receives from j
    assert sc.formation.adjacency.tolist() == [
        [0, 1, 1, 1, 1],
        [0, 0, 0, 0, 1],
        [0, 1, 0, 0, 1],
        [0, 0, 0, 0, 1],
        [0, 0, 0, 0, 0],
    ]
    assert sc.formation.eps.tolist() == [[-1.5, 1.5], [-1.5, -1.5], [-3, 1.5], [-3, -1.5], [0, 0]]
    assert sc.formation.goals[0].tolist() == [13.5, 16.5]
    assert np.allclose(sc.start.psi, math.pi / 4)  # compass 45 deg = north-east = ENU pi/4
    assert sc.start.q[4].tolist() == [0.0, 0.0] and sc.start.v.tolist() == [2.5] * 5
    assert sc.limits.n_max_m_s2 == pytest.approx(10 * G0)
    assert sc.limits.w_max_rad_s == pytest.approx(7.0 / 0.5)
    assert sc.method is Method.LTM_APF and sc.plant is Plant.FW
    assert sc.params.nav_mode is NavMode.MOVING
    assert sc.obstacles.centre.tolist() == [[4.5, 5.2], [8.0, 7.2], [10.5, 10.0]]
    assert sc.obstacles.radius.tolist() == [1.0, 1.0, 1.2]
    assert sc.control_rate_hz == 20 and sc.physics_dt_s == 0.01 and sc.duration_s == 40.0


@pytest.mark.parametrize(
    ("heading_deg", "psi_rad"),
    [
        (0.0, math.pi / 2),
        (90.0, 0.0),
        (180.0, -math.pi / 2),
        (270.0, math.pi),
        (-90.0, math.pi),
        (315.0, 3 * math.pi / 4),
        (360.0, math.pi / 2),
    ],
)
def test_compass_heading_to_enu(tmp_path: Path, heading_deg: float, psi_rad: float) -> None:
    path = variant(
        tmp_path,
        "uav5: {x: 0.0, y: 0.0, heading_deg: 45.0",
        f"uav5: {{x: 0.0, y: 0.0, heading_deg: {heading_deg}",
    )
    psi = load_mission(path).to_scenario().start.psi[4]
    assert psi == pytest.approx(psi_rad)
    assert -math.pi < psi <= math.pi


def test_overrides_and_params(tmp_path: Path) -> None:
    path = variant(tmp_path, "  delta: 0.45\n", "  delta: 0.3\n  c1_gamma: 1.5\n  extra: {a: 1}\n")
    m = load_mission(path)
    sc = m.to_scenario(method=Method.APF, plant=Plant.DI)
    assert sc.method is Method.APF and sc.plant is Plant.DI
    assert sc.params.delta == 0.3 and sc.params.c1_gamma == 1.5 and sc.params.extra == {"a": 1.0}
    assert sc.params.k_p == (0.3, 0.5, 0.1)
    assert sc.params.rho0_m == LawParams().rho0_m  # untouched fields keep the defaults


def test_static_navigation(tmp_path: Path) -> None:
    m = load_mission(variant(tmp_path, "navigation: moving", "navigation: static"))
    assert m.to_scenario().params.nav_mode is NavMode.STATIC
    assert m.to_scenario(navigation=NavMode.MOVING).params.nav_mode is NavMode.MOVING


def test_mission_without_sim_start_cannot_be_simulated(tmp_path: Path) -> None:
    text = REFERENCE.read_text(encoding="utf-8")
    text = text[: text.index("sim:")]
    path = tmp_path / "nostart.yaml"
    path.write_text(text, encoding="utf-8")
    m = load_mission(path)  # fine for a flight: the start comes from telemetry
    with pytest.raises(MissionError) as info:
        m.to_scenario()
    assert info.value.field == "sim.start" and info.value.path == str(path)
    assert m.source == str(path)


def test_mission_from_dict_and_model_is_frozen() -> None:
    import yaml

    data = yaml.safe_load(REFERENCE.read_text(encoding="utf-8"))
    m = mission_from_dict(data)
    assert isinstance(m, Mission)
    with pytest.raises(ValueError, match="frozen"):
        m.name = "x"  # type: ignore[misc]
    data["aircraft"][0]["system_id"] = 0
    with pytest.raises(MissionError) as info:
        mission_from_dict(data, "inline")
    assert info.value.field == "aircraft[0].system_id" and info.value.path == "inline"


def test_scale_carries_the_defaults_and_params_stay_as_written(tmp_path: Path) -> None:
    path = variant(
        tmp_path,
        "params:                          # any field of guidance.core.params.LawParams\n",
        "scale: {length: 10.0, time: 2.0}\nparams:\n  r_goal_m: 3.0\n  extra: {e1_hold_s: 0.5}\n",
    )
    p = load_mission(path).law_params()
    d = LawParams()
    assert p.rho0_m == 10.0 * d.rho0_m and p.v_ref_m_s == 5.0 * d.v_ref_m_s
    assert p.c1_gamma == d.c1_gamma / 4.0 and p.b0_bar == d.b0_bar * 25.0
    # overrides are in the mission's own units, not scaled: r_goal, and the file's delta 0.45
    assert p.r_goal_m == 3.0 and p.delta == 0.45
    assert p.extra["e1_hold_s"] == 0.5 and p.extra["frozen_look_m"] == 25.0


@pytest.mark.parametrize(
    ("new", "field", "words"),
    [
        ("scale: {length: 0.0}\nparams:\n", "scale.length", "greater than 0"),
        ("scale: {length: 2.0, tme: 1.0}\nparams:\n", "scale.tme", "no key"),
        ("scale: {length: 2.0, time: -1}\nparams:\n", "scale.time", "greater than 0"),
        ("scale: {length: '2'}\nparams:\n", "scale.length", "number"),
    ],
)
def test_bad_scale_is_refused(tmp_path: Path, new: str, field: str, words: str) -> None:
    params = "params:                          # any field of guidance.core.params.LawParams\n"
    err = refused(variant(tmp_path, params, new))
    assert err.field == field
    assert words in err.expected
