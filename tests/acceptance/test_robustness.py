"""The paper missions' ltm-apf acceptance (spec section 6) under the wire's observation noise.

Over MAVLink the law sees positions to ~1 cm (1e-7 deg), headings from cm/s velocities and
samples of some age (guidance/simulate.py's observation model: `paper_flights.NOISE_SETTINGS`).
Every ltm-apf line of spec section 6 is flown here with 2 cm of position noise, and with that
plus 1 deg of heading noise, over several seeds, and each run must meet the case's full
acceptance (`paper_flights.acceptance_failures`, the thresholds of test_paper_scenarios.py):
the outcome of a paper mission must not depend on centimetre-level noise. The wider sweep
(8 seeds, and a whole control tick of dead-reckoned age) is bench/bench_robustness.py.
"""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
from paper_flights import LTM_CASES, NOISE_SETTINGS, acceptance_failures, fly_noisy

from guidance.core.kinematics import Setpoint
from guidance.simulate import Uplink

SEEDS = (0, 1, 2, 3)

# Not robust yet (measured over 16 seeds, bench/RESULTS.md): S0-fw with heading noise: the
# FW setpoint is the observed heading plus the law's turn, so 1 deg of heading noise goes
# straight into the command, and e_F / e_T(8 s) reach 0.10-0.14 m against 0.10 m in 7 of 16
# seeds (these four seeds happen to pass: it is marked all the same). S6, marked until the
# E6 heading guard (guidance/core/obstacle_guard.py), meets it in 16 of 16 seeds with
# either setting since (it missed in 3-5: an aircraft headed at row 1's or row 2's
# obstacles too near to turn away, clearance 0.13-0.24 m against 0.25 m).
# Non-strict: they fly and assert everything on every run; an XPASS shows in the report.
NOT_ROBUST = {("S0-fw", "wire")}


def _params() -> list[object]:
    out = []
    for case, mission, plant, nav in LTM_CASES:
        for setting in ("pos2cm", "wire"):
            marks = (
                [pytest.mark.xfail(strict=False, reason="not robust yet: see NOT_ROBUST")]
                if (case, setting) in NOT_ROBUST
                else []
            )
            out.append(
                pytest.param(
                    case, mission, plant, nav, setting, id=f"{case}-{setting}", marks=marks
                )
            )
    return out


@pytest.mark.parametrize(("case", "mission", "plant", "navigation", "setting"), _params())
def test_paper_case_meets_its_acceptance_under_observation_noise(
    case: str, mission: str, plant: object, navigation: object, setting: str
) -> None:
    failed = {}
    for seed in SEEDS:
        run = fly_noisy(mission, plant, navigation, seed, **NOISE_SETTINGS[setting])  # type: ignore[arg-type]
        why = acceptance_failures(case, run)
        if why:
            failed[seed] = why
    assert not failed, f"{case} with {setting}: {failed}"


def test_noise_changes_what_the_law_sees_and_the_seed_fixes_it() -> None:
    # the check is not vacuous: noise does move the flight, and a seed reproduces it
    _, mission, plant, nav = LTM_CASES[2]  # S1
    clean = fly_noisy(mission, plant, nav, 0)
    a = fly_noisy(mission, plant, nav, 3, **NOISE_SETTINGS["wire"])
    b = fly_noisy(mission, plant, nav, 3, **NOISE_SETTINGS["wire"])
    assert (a.trajectory.q == b.trajectory.q).all()
    assert a.trajectory.q.shape != clean.trajectory.q.shape or (
        abs(a.trajectory.q - clean.trajectory.q).max() > 1e-3
    )


def test_law_overrides_reach_the_flight_and_extra_is_merged() -> None:
    # fly_noisy(law=...), bench_robustness's --params: a field of LawParams is replaced, an
    # `extra` entry is added to the mission's own, and the flight is flown with them
    _, mission, plant, nav = LTM_CASES[2]  # S1
    base = fly_noisy(mission, plant, nav, 0)
    soft = fly_noisy(mission, plant, nav, 0, law={"sep_gain": 0.5, "extra": {"probe": 1.0}})
    assert soft.scenario.params.sep_gain == 0.5
    assert base.scenario.params.sep_gain != 0.5
    assert soft.scenario.params.extra == {**base.scenario.params.extra, "probe": 1.0}
    shape = base.trajectory.q.shape == soft.trajectory.q.shape
    assert not shape or abs(base.trajectory.q - soft.trajectory.q).max() > 1e-6
    with pytest.raises(TypeError, match="no_such_field"):
        fly_noisy(mission, plant, nav, 0, law={"no_such_field": 1.0})


def test_station_keeping_flies_arrived_aircraft_on_until_all_are_in() -> None:
    # simulate(station_keep=True), the service's default at the target: an arrived aircraft
    # flies on under the law; by default (D22) it is frozen where it arrived
    _, mission, plant, nav = LTM_CASES[2]  # S1
    frozen = fly_noisy(mission, plant, nav, 0)
    kept = fly_noisy(mission, plant, nav, 0, station_keep=True)
    for run in (frozen, kept):
        t_arr = run.trajectory.arrival_t
        assert np.all(np.isfinite(t_arr))  # everyone in, and the run ends when all are
        assert run.trajectory.t[-1] == pytest.approx(np.max(t_arr), abs=0.051)
    first = int(np.argmin(kept.trajectory.arrival_t))
    for run, moves in ((frozen, False), (kept, True)):
        tr = run.trajectory
        after = tr.t >= tr.arrival_t[first] + 0.05
        path = np.hypot(*np.diff(tr.q[after, first], axis=0).T).sum()
        assert bool(path > 0.5) is moves, (moves, path)
        # the station keeping aircraft is under the law: its commands are recorded
        assert bool(np.isfinite(tr.heading_cmd[after, first][:-1]).all()) is moves
    assert kept.metrics["collisions"] == 0


def _setpoint(n: int, value: float) -> Setpoint:
    return Setpoint(np.full(n, value), np.full(n, 2.0 + value), np.full(n, 50.0))


def test_uplink_delivers_setpoints_late_and_a_lost_one_leaves_the_last_received() -> None:
    # simulate's cmd_delay_ticks / cmd_loss: what each aircraft flies at tick k
    late = Uplink(2, 2, 0.0, None)
    flown = []
    for k in range(6):
        if k != 4:  # tick 4: a host stall, no setpoint made; the ones on the way still land
            late.send(k, _setpoint(2, float(k)), np.zeros((2, 2)))
        flown.append(float(late.flown(k)[0][0]))
    assert flown == [0.0, 0.0, 0.0, 1.0, 2.0, 3.0]  # the first at once, then two ticks late
    lossy = Uplink(3, 0, 0.25, np.random.default_rng(7))
    prev = None
    fresh = 0
    for k in range(2000):
        lossy.send(k, _setpoint(3, float(k)), np.full((3, 2), float(k)))
        h, v, _, u = lossy.flown(k)
        assert np.all(h <= k) and np.array_equal(v, 2.0 + h) and np.array_equal(u[:, 0], h)
        if prev is not None:  # either this tick's or, lost, the last one received
            assert np.all((h == k) | (h == prev))
        fresh += int(np.count_nonzero(h == k))
        prev = h
    assert abs(fresh / 6000 - 0.75) < 0.03  # 4.7 standard deviations of the binomial
    with pytest.raises(RuntimeError, match="before the first send"):
        Uplink(1, 0, 0.0, None).flown(0)


def test_lost_and_late_setpoints_change_the_flight_and_bad_values_are_refused() -> None:
    _, mission, plant, nav = LTM_CASES[2]  # S1
    clean = fly_noisy(mission, plant, nav, 0)
    for opts in ({"cmd_loss": 0.1}, {"cmd_delay_ticks": 1}):
        a = fly_noisy(mission, plant, nav, 4, **opts)
        b = fly_noisy(mission, plant, nav, 4, **opts)
        assert np.array_equal(a.trajectory.q, b.trajectory.q)  # the seed fixes the losses
        n = min(a.trajectory.q.shape[0], clean.trajectory.q.shape[0])
        assert abs(a.trajectory.q[:n] - clean.trajectory.q[:n]).max() > 1e-3, opts
    for bad, name in (({"cmd_loss": 1.0}, "cmd_loss"), ({"cmd_delay_ticks": -1}, "cmd_delay")):
        with pytest.raises(ValueError, match=name):
            fly_noisy(mission, plant, nav, 0, **bad)


@pytest.mark.parametrize("ticks", [2, 4])
def test_s1_takes_a_round_trip_of_several_ticks_predicted_through_the_setpoints(
    ticks: int,
) -> None:
    # samples 2 and 4 control ticks old (a 100 and 200 ms round trip at 20 Hz), on the wire
    # with a tenth of the setpoints lost and station keeping: predicted on their arc, two
    # ticks made S1 late in 83-200 of 200 seeds (a 3-tick limit cycle of the slot capture,
    # bench/RESULTS.md 2026-12-13); predicted through the setpoints sent since, every
    # aircraft is in well within the case's bound, with no contact
    _, mission, plant, nav = LTM_CASES[2]  # S1
    setting = {**NOISE_SETTINGS["lossy"], "obs_delay_ticks": ticks}
    for seed in SEEDS:
        run = fly_noisy(mission, plant, nav, seed, **setting)  # type: ignore[arg-type]
        assert not acceptance_failures("S1", run), (seed, acceptance_failures("S1", run))
        arrival = list(run.metrics["arrival_s"].values())
        assert all(t is not None and t < 12.0 for t in arrival), (seed, arrival)


def test_the_double_integrator_s_aged_samples_are_predicted_on_their_arc() -> None:
    # the DI plant flies u, not the heading setpoints: predicted through those (as the FW
    # plant's are), S3-di's formation arrived after 25 s in 185 of 200 seeds of `aged`
    case = "S3-di"
    _, mission, plant, nav = next(c for c in LTM_CASES if c[0] == case)
    for seed in SEEDS:
        run = fly_noisy(mission, plant, nav, seed, **NOISE_SETTINGS["aged"])
        assert not acceptance_failures(case, run), (seed, acceptance_failures(case, run))


def test_an_autopilot_slower_than_the_model_must_be_told_in_the_mission(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    # the aircraft's heading and speed holds six times slower (0.3 s) than the bundled
    # simulator's (0.05 s), two ticks of age, the wire, a tenth of the setpoints lost: with
    # the mission's limits.heading_tau_s / speed_tau_s saying so, the law's setpoint lead and
    # the prediction through the setpoints model it and S1 flies in; left at the default,
    # aircraft are still out at 15 s (seeds 0-2 all: bench/RESULTS.md 2026-12-13)
    import dataclasses

    from paper_flights import MISSIONS, Run

    import guidance.simulate as offline
    from guidance.metrics import compute_metrics
    from guidance.mission import load_mission

    plant_tau = 0.3
    steps, step = offline.fw_steps, offline.fw_step

    def slow(af: Any) -> Any:
        return dataclasses.replace(af, tau_heading_s=plant_tau, tau_speed_s=plant_tau)

    monkeypatch.setattr(
        offline, "fw_steps", lambda p, h, v, a, af, dt, n, active=None: steps(
            p, h, v, a, slow(af), dt, n, active=active
        )
    )  # fmt: skip
    monkeypatch.setattr(
        offline, "fw_step", lambda p, h, v, a, af, dt, active=None: step(
            p, h, v, a, slow(af), dt, active=active
        )
    )  # fmt: skip
    m = load_mission(MISSIONS / "paper-fig8-obstacles.yaml")
    setting = {**NOISE_SETTINGS["lossy"], "obs_delay_ticks": 2}
    runs = {}
    for told in (True, False):
        sc = m.to_scenario()
        if told:
            lim = dataclasses.replace(sc.limits, tau_heading_s=plant_tau, tau_speed_s=plant_tau)
            sc = dataclasses.replace(sc, limits=lim)
        traj = offline.simulate(sc, seed=0, **setting)
        runs[told] = Run(sc, traj, compute_metrics(sc, traj, obstacle_ids=m.obstacle_ids()))
    assert not acceptance_failures("S1", runs[True]), acceptance_failures("S1", runs[True])
    assert max(runs[True].metrics["arrival_s"].values()) < 12.0
    assert any("arrivals after" in f for f in acceptance_failures("S1", runs[False]))


def pocket_s(run: Any) -> float:
    """uav3's time in S6's pocket (x < 3.6 m, 3.8 < y < 7 m, south-west of row 1's left gap)."""
    x, y = run.trajectory.q[:, 2, 0], run.trajectory.q[:, 2, 1]
    inside = (x < 3.6) & (y > 3.8) & (y < 7.0)
    return float(np.count_nonzero(inside) * np.median(np.diff(run.trajectory.t)))


@pytest.mark.parametrize(
    ("seed", "refinement", "late_after_s", "pocket_margin_s", "base"),
    [
        # seed 232: uav3, pushed back from row 1's left gap by the leader, takes the o2-o6
        # gap from the pocket south of o2; in its mouth o6 leaves E1's +-90 deg view, the gap
        # shows as the open sector beyond o2, and without the refinement
        # (formation_law.keep_gap_out_of_view) o2's full push turns it back: it circled in
        # the pocket until 22.7 s (17.6 s in it, against 5.8 s)
        pytest.param(232, "e1_gap_out_of_view", 18.0, 8.0, {}, id="gap-out-of-view"),
        # seed 82: uav3, latched right along o1's west face and flying east, loses the passage
        # it holds (the open sector beyond o3) from E1's view, which is centred on its goal
        # bearing, while it still flies toward it. Situation 3 then ranks the o2-o6 gap first,
        # 130 deg to its left: without the refinement (LawParams.e1_no_turn_back,
        # formation_law._held_ahead) it turns back into the pocket, circles there and is in
        # at 15.6 s (6.8 s in it, against 1.9 s; 17.5 s before E5 pursued at the full turn
        # rate, kinematics.TurnLead); with it the held passage is found in the
        # +-pi view (as the o3-o7 gap) and kept. Flown without E4 in trail (sep_trail_m),
        # which came after it and reshuffled this seed (uav3 in at 13.25 s without the
        # refinement); of 2000 seeds none shows this turn back as clearly with both on (in
        # the 3 that the refinement takes from after 16 s to within 15 s, uav3's time in
        # the pocket is the same either way)
        pytest.param(82, "e1_no_turn_back", 15.0, 3.0, {"sep_trail_m": 0.0}, id="no-turn-back"),
    ],
)
def test_s6_pocket_orbit_mended_by_its_e1_refinement(
    seed: int, refinement: str, late_after_s: float, pocket_margin_s: float, base: dict[str, Any]
) -> None:
    # a seed of `wirek` (the wire's noise, station keeping): in by 15 s with the refinement,
    # uav3 late and longer in the pocket without it (both on the law `base` changes)
    _, mission, plant, nav = next(c for c in LTM_CASES if c[0] == "S6")
    kept = fly_noisy(mission, plant, nav, seed, law=base, **NOISE_SETTINGS["wirek"])
    bare = fly_noisy(
        mission, plant, nav, seed, law={**base, refinement: False}, **NOISE_SETTINGS["wirek"]
    )
    assert not acceptance_failures("S6", kept), acceptance_failures("S6", kept)
    late = bare.metrics["arrival_s"]["uav3"]
    assert late is None or late > late_after_s, late
    assert pocket_s(bare) > pocket_s(kept) + pocket_margin_s, (pocket_s(bare), pocket_s(kept))


def test_s6_followers_held_in_trail_through_a_gap_keep_apart() -> None:
    # seed 104 of `wirek` (the wire's noise, station keeping): with E4 in trail
    # (LawParams.sep_trail_m, separation.trail_speed_cap) S6 meets its acceptance; without
    # it uav2 runs up behind uav3 in row 1's right gap, the flight goes another way from there,
    # and uav1 and uav3 touch south of o4 at 5.1 s (0.15 m against d_coll 0.2 m)
    _, mission, plant, nav = next(c for c in LTM_CASES if c[0] == "S6")
    held = fly_noisy(mission, plant, nav, 104, **NOISE_SETTINGS["wirek"])
    free = fly_noisy(mission, plant, nav, 104, law={"sep_trail_m": 0.0}, **NOISE_SETTINGS["wirek"])
    assert not acceptance_failures("S6", held), acceptance_failures("S6", held)
    assert free.metrics["min_separation_m"] < 0.2 < held.metrics["min_separation_m"] - 0.3
