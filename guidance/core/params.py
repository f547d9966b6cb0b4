"""Parameters of the LTM-APF law and the fixed-wing limits (spec section 4).

[P] values come from the paper; the rest are the spec's proposed defaults (tunable; the
acceptance thresholds of spec section 6 are not). Every mission file maps onto these.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from enum import StrEnum

G0 = 9.80665  # m/s^2; the paper's "10 G" is 10 * G0 (spec D21)


class Method(StrEnum):
    """The three methods of the spec section 0."""

    APF = "apf"  # conventional baseline: all k_p = 0 (w = 1), no Alg. 1, no extensions
    LTM_LITERAL = "ltm-literal"  # the paper as printed: LTM weights + Alg. 1 boosting only
    LTM_APF = "ltm-apf"  # default: LTM + the spec's extensions E1-E3


class Plant(StrEnum):
    """The two plants of the spec section 0."""

    FW = "fw"  # fixed-wing unicycle, eqs 12-19 (what flies over MAVLink)
    DI = "di"  # double integrator, eq 17 (where stalls are observable)


class NavMode(StrEnum):
    """Navigation reference of spec D5."""

    MOVING = "moving"  # the gamma-point moves at v_ref toward the target, then stops
    STATIC = "static"  # q_gamma = target from t = 0


@dataclass(frozen=True, slots=True)
class Limits:
    """Fixed-wing constraints, eqs 18-19 (spec 1.7, D21)."""

    r_min_m: float = 0.5  # [P] minimum turning radius
    n_max_m_s2: float = 10.0 * G0  # [P] maximum overload, 10 G
    v_min_m_s: float = 1.0
    v_max_m_s: float = math.sqrt(0.5 * 10.0 * G0)  # eq 19 at v_max: sqrt(R_min n_max) = 7.00
    w_max_rad_s: float = math.sqrt(0.5 * 10.0 * G0) / 0.5  # v_max / R_min = 14 rad/s
    a_t_max_m_s2: float = 5.0  # |n_v| bound
    a_di_m_s2: float = 20.0  # |u| bound of the DI plant
    # the autopilot's response to a heading / speed setpoint, as a first-order lag (its time
    # constant): what the law's setpoint lead and the prediction of each sample across its
    # age assume (kinematics); the bundled simulator's airframe flies it
    tau_heading_s: float = 0.05
    tau_speed_s: float = 0.05

    def __post_init__(self) -> None:
        for name in ("r_min_m", "n_max_m_s2", "v_min_m_s", "v_max_m_s", "w_max_rad_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"Limits.{name} must be finite and > 0, got {value!r}")
        if not self.v_min_m_s < self.v_max_m_s:
            raise ValueError(
                f"Limits: v_min_m_s ({self.v_min_m_s}) must be below v_max_m_s ({self.v_max_m_s})"
            )
        for name in ("a_t_max_m_s2", "a_di_m_s2", "tau_heading_s", "tau_speed_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"Limits.{name} must be finite and > 0, got {value!r}")


# The documented tuning knobs of `LawParams.extra` that formation_law reads, with the value
# it uses when a key is absent (frozen_r_m falls back to d_coll_u_m instead); one table, read
# by the law and by guidance.core.scaling, which must carry the defaults to a mission's scale
EXTRA_DEFAULTS: dict[str, float] = {
    "frozen_look_m": 2.5,  # E1 look along a fixed-wing's heading at frozen aircraft (no E4)
    "e1_hold_s": 1.0,  # E1 hysteresis: an episode outlives a clear look-ahead by this
    "e1_hold_ratio": 0.8,  # E1 passage hold: kept while within this ratio of the best P
}


@dataclass(frozen=True, slots=True)
class LawParams:
    """Gains and constants of the LTM-APF law (spec 1.2-1.9 and section 4)."""

    # LTM, eqs 3-7 and D6, D7, D11
    delta: float = 0.45  # [P] distance-factor weight
    k_p: tuple[float, float, float] = (0.3, 0.5, 0.1)  # [P] k_p1, k_p2, k_p3
    k_p_boost: tuple[float, float, float] = (1.5, 2.0, 1.2)  # Alg. 1, each > 1
    dr_max_m: float = 5.0  # detection range
    ltm_normalize: bool = True  # D6: P in [0, 1]; False restores eq 7 as printed
    p_floor: float = 0.05
    w_cap: float = 20.0
    tau_p_s: float = 0.2  # low-pass of P (D11)
    # attraction, eq 8 and consensus of eq 20
    k_a: float = 1.0
    c1_alpha: float = 0.5
    c2_alpha: float = 0.5
    # repulsion, eqs 9-10 (C1 form, D12)
    c1_beta: float = 1.0
    c2_beta: float = 1.0
    m_s_m: float = 0.25  # safety margin: d_lim = r + m_s
    rho0_m: float = 2.0
    b0_bar: float = 2.0
    c0_m: float = 0.5
    d_lim_u_m: float = 0.3
    rho1_m: float = 0.9
    # re-tuned by the core helper (spec 4 proposes 1.0): in 200 random obstacle fields
    # (bench/bench_montecarlo.py) b1 = 1 let fixed-wings close below d_coll in ~6 % of the
    # fields; 6 halves that. (rho1 = 1.1 did better there but broke S4's e_F(8 s).)
    b1_bar: float = 6.0
    c1_m: float = 0.2
    d_coll_u_m: float = 0.2  # inter-UAV collision distance (metrics)
    # navigation, eq 20 u_gamma and D5, D22
    c1_gamma: float = 1.0
    c2_gamma: float = 2.0
    v_ref_m_s: float = 2.5
    r_goal_m: float = 0.5
    nav_mode: NavMode = NavMode.MOVING
    # Alg. 1 (windowed detector of spec 1.6; literal eq 11 for DI)
    lambda_w_m: float = 0.3
    t_w_s: float = 2.0
    lambda_literal_m: float = 5e-4
    literal_persist_steps: int = 50
    t_esc_min_s: float = 1.0
    t_esc_max_s: float = 15.0
    # E1 avoidance episode
    m_a_m: float = 0.25
    l_b_m: float = 2.0
    tie_tolerance: float = 0.02
    f_dis: float = 0.1
    # E4 (extension beyond the paper and the spec, ltm-apf only; guidance/core/separation.py):
    # predictive inter-aircraft separation from the closest point of approach (CPA) of
    # straight flight, found by the Monte Carlo's crossing fixed-wings (see that module)
    sep_enabled: bool = True
    sep_d_m: float = 0.6  # wanted miss distance at CPA (below the 1.5 m slot spacing)
    sep_horizon_s: float = 1.0  # look-ahead of the CPA prediction
    sep_range_m: float = 4.0  # pairs farther apart than this are not predicted
    sep_gain: float = 2.0  # times the acceleration that would just restore sep_d_m by CPA
    sep_t_floor_s: float = 0.25  # lower bound on the time to CPA in the acceleration
    sep_a_max_m_s2: float = 40.0  # cap of one pair's E4 acceleration
    sep_tau_s: float = 0.1  # the wanted miss grows by this times the closing speed
    # E4 pass-side decision with hysteresis between two aircraft under control (robustness
    # extension, separation.separation_accel_sided): the side a pair passes on changes only
    # on a lateral miss of sep_deadband_m the other way, and a new encounter inside it turns
    # right; a few times the noise of the predicted miss over MAVLink (~1 cm positions,
    # ~1 deg headings: a few cm). False: the plain m/|m| push.
    sep_latch: bool = True
    sep_deadband_m: float = 0.1
    # E4 right of way (robustness extension): the overtaking aircraft takes the whole
    # correction (formation_law, E4 share; S4's in-trail followers at the gap)
    sep_overtake: bool = True
    # E4 in trail (robustness extension, ltm-apf FW only; separation.trail_speed_cap): a
    # follower behind another aircraft within this distance, through gaps that share a wall,
    # flies no faster than it; 0 disables
    sep_trail_m: float = 1.5
    # E5 (extension, ltm-apf FW only): pure pursuit of the slot within this distance once the
    # reference has stopped (D22 capture); 0 disables (formation_law, FW kinematics)
    capture_r_m: float = 1.5
    # E1 refinement (extension, ltm-apf only): keep the latched side when giving it up would
    # need a turn whose minimum-radius circle cuts a limit circle (formation_law._choose)
    e1_keep_side: bool = True
    # E6 (extension, ltm-apf FW only): the heading guard looks at limit circles nearer than
    # the turn radius plus this much flight (obstacle_guard); 0 disables
    guard_react_s: float = 0.1
    # E1 refinement (extension, ltm-apf only): a gap whose sector contains the reference
    # bearing counts as on the latched side (avoidance_strategy.passage_side)
    e1_gap_ahead: bool = True
    # E1 refinement (extension, ltm-apf only): a held gap one of whose walls has left the
    # +-pi/2 view stays the passage while the aircraft is short of it
    # (formation_law.keep_gap_out_of_view)
    e1_gap_out_of_view: bool = True
    # E1 refinement (extension, ltm-apf only; with e1_keep_side): a side flip that would turn
    # more than pi/2 off the heading gives way to the passage held last tick when that has
    # only left the view and is still ahead (formation_law._held_ahead)
    e1_no_turn_back: bool = True
    # E7 (extension beyond the paper and the spec, off by default; GuidanceLaw keep_arrived,
    # the service's station keeping, in moving navigation): with keep_orbit_r_m > 0, once
    # the navigation point has stopped at the target and every active aircraft has arrived
    # (or keep_orbit_wait_s has passed), it goes on round a clockwise circle of
    # keep_orbit_r_m through the target at keep_orbit_v_m_s, and the formation flies it
    # rigidly. It keeps station keepers apart (bench/bench_station_keeping.py: S1 0 of 40
    # seeds within sep_d, against 16 of 40 with each pursuing its own slot), but it is off:
    # over MAVLink with lossy links 5 of 289 flights with it failed (2 of 280 without). Twice
    # a straggler sent after the moving slot never came within r_goal of its own (the flight
    # ran to its duration); once two touched while station keeping, twice two aircraft after
    # the hand-back (once 0.5 s into the orbit). With it on, the wait is longer than the
    # paper's arrival windows after the stop (S1, S6: 15 s, the point stopping at 8.5 s): a
    # straggler that would still make it otherwise chases a moving slot instead (5 s: S6
    # with noise and a tick of age, 2 of 96 seeds in at 17.8 s, not before 15 s)
    keep_orbit_r_m: float = 0.0
    keep_orbit_v_m_s: float = 1.5
    keep_orbit_wait_s: float = 8.0
    extra: dict[str, float] = field(default_factory=dict)  # room for documented tuning knobs

    def __post_init__(self) -> None:
        positive = (
            "dr_max_m",
            "p_floor",
            "w_cap",
            "tau_p_s",
            "rho0_m",
            "b0_bar",
            "c0_m",
            "d_lim_u_m",
            "rho1_m",
            "b1_bar",
            "c1_m",
            "v_ref_m_s",
            "r_goal_m",
            "t_w_s",
            "sep_d_m",
            "sep_horizon_s",
            "sep_range_m",
            "sep_gain",
            "sep_t_floor_s",
            "sep_a_max_m_s2",
        )
        for name in positive:
            value = getattr(self, name)
            if not (math.isfinite(value) and value > 0.0):
                raise ValueError(f"LawParams.{name} must be finite and > 0, got {value!r}")
        if not (math.isfinite(self.sep_deadband_m) and self.sep_deadband_m >= 0.0):
            raise ValueError(
                f"LawParams.sep_deadband_m must be finite and >= 0, got {self.sep_deadband_m!r}"
            )
        if not (math.isfinite(self.sep_tau_s) and self.sep_tau_s >= 0.0):
            raise ValueError(f"LawParams.sep_tau_s must be finite and >= 0, got {self.sep_tau_s!r}")
        if not (math.isfinite(self.sep_trail_m) and self.sep_trail_m >= 0.0):
            raise ValueError(
                f"LawParams.sep_trail_m must be finite and >= 0, got {self.sep_trail_m!r}"
            )
        if not (math.isfinite(self.capture_r_m) and self.capture_r_m >= 0.0):
            raise ValueError(
                f"LawParams.capture_r_m must be finite and >= 0, got {self.capture_r_m!r}"
            )
        for name in ("keep_orbit_r_m", "keep_orbit_wait_s"):
            value = getattr(self, name)
            if not (math.isfinite(value) and value >= 0.0):
                raise ValueError(f"LawParams.{name} must be finite and >= 0, got {value!r}")
        if not (math.isfinite(self.keep_orbit_v_m_s) and self.keep_orbit_v_m_s > 0.0):
            raise ValueError(
                f"LawParams.keep_orbit_v_m_s must be finite and > 0, got {self.keep_orbit_v_m_s!r}"
            )
        if len(self.k_p) != 3 or len(self.k_p_boost) != 3:
            raise ValueError("LawParams.k_p and k_p_boost must each have three entries")
        if any(k <= 1.0 for k in self.k_p_boost):
            raise ValueError(f"LawParams.k_p_boost must each be > 1 (Alg. 1), got {self.k_p_boost}")
        if self.m_s_m + self.rho0_m > self.dr_max_m:
            raise ValueError(
                "LawParams: the repulsion domain must lie inside the detection range "
                f"(m_s + rho0 = {self.m_s_m + self.rho0_m} > dr_max = {self.dr_max_m})"
            )
