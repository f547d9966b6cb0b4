"""The offline fast-time runner: the core at the control rate against `vehicle_sim.world`.

No network and no clock: the law ticks every 1/control_rate_hz of simulated time, the plant
(fw_step under its simulated inner loop, or di_step) steps at physics_dt_s in between, and
the run goes as fast as the machine does. Deterministic: the same scenario and seed give the
same trajectory bit for bit. Arrived aircraft are frozen (spec D22: handed to loiter) and
stay visible to the others; the run ends at duration_s or when every aircraft has arrived.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from guidance.core.formation_law import GuidanceLaw
from guidance.core.kinematics import (
    FloatArray,
    Setpoint,
    predict_on_arc,
    predict_sample,
)
from guidance.core.params import Plant
from guidance.core.scenario import Scenario
from guidance.trajectory import FlightEvent, Trajectory
from vehicle_sim.world import (
    AirframeLimits,
    ObstacleField,
    PlantState,
    contacts,
    di_step,
    fw_step,
    fw_steps,
)


def airframe_limits(scenario: Scenario) -> AirframeLimits:
    """The simulated airframe with the scenario's limits (eqs 18-19) and inner loop."""
    lim = scenario.limits
    return AirframeLimits(
        v_min_m_s=lim.v_min_m_s,
        v_max_m_s=lim.v_max_m_s,
        w_max_rad_s=lim.w_max_rad_s,
        r_min_m=lim.r_min_m,
        n_max_m_s2=lim.n_max_m_s2,
        a_t_max_m_s2=lim.a_t_max_m_s2,
        a_di_m_s2=lim.a_di_m_s2,
        tau_heading_s=lim.tau_heading_s,
        tau_speed_s=lim.tau_speed_s,
    )


def make_law(
    scenario: Scenario, airframe: AirframeLimits | None = None, *, keep_arrived: bool = False
) -> GuidanceLaw:
    """The guidance law of a scenario, its setpoint lead matched to the simulated inner loop."""
    af = airframe or airframe_limits(scenario)
    return GuidanceLaw(
        scenario.formation,
        scenario.params,
        scenario.limits,
        scenario.method,
        scenario.plant,
        1.0 / scenario.control_rate_hz,
        tau_heading_s=af.tau_heading_s,
        tau_speed_s=af.tau_speed_s,
        inner_dt_s=scenario.physics_dt_s,
        altitude_m=scenario.altitude_m,
        keep_arrived=keep_arrived,
    )


def _could_touch(q: np.ndarray, world: ObstacleField, d_coll: float, reach: float) -> bool:
    """Whether any aircraft is within `reach` of a contact (obstacle edge or d_coll of another)."""
    return _ContactGate(world, d_coll, reach, q.shape[0])(q)


class _ContactGate:
    """`_could_touch` with its per-run constants (limits squared, aircraft pairs) made once."""

    def __init__(self, world: ObstacleField, d_coll: float, reach: float, n: int) -> None:
        self.centre = world.centre
        lim = world.radius + 0.5 * reach
        self.lim2 = lim * lim
        self.iu0, self.iu1 = np.triu_indices(n, k=1)
        self.s2_max = (d_coll + reach) ** 2

    def __call__(self, q: np.ndarray) -> bool:
        if self.lim2.size:
            d = q[:, None, :] - self.centre[None, :, :]
            dx, dy = d[..., 0], d[..., 1]
            if (dx * dx + dy * dy < self.lim2).any():
                return True
        if self.iu0.size == 0:
            return False
        dq = q[self.iu0] - q[self.iu1]
        sx, sy = dq[:, 0], dq[:, 1]
        return bool((sx * sx + sy * sy < self.s2_max).any())


class Uplink:
    """The setpoints on their way to the aircraft (simulate's cmd_delay_ticks and cmd_loss).

    `send(k, setpoint, u)` hands over tick k's setpoint; `flown(k)` is what each aircraft
    flies at tick k: the setpoint of tick k - delay_ticks, or, where that one was lost (each
    aircraft's independently, with probability `loss`), the last one it received. The first
    setpoint sent is flown at once (before it the aircraft flies its own start).
    """

    def __init__(
        self, n: int, delay_ticks: int, loss: float, rng: np.random.Generator | None
    ) -> None:
        if loss > 0.0 and rng is None:
            raise ValueError("Uplink: a loss needs a random generator")
        self._n, self._delay, self._loss, self._rng = n, delay_ticks, loss, rng
        self._queue: list[tuple[int, Setpoint, FloatArray]] = []
        self._flown: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None = None

    def send(self, k: int, setpoint: Setpoint, u: FloatArray) -> None:
        # the first at once; and with nothing to delay or lose (the plain run) every one, with
        # no queue in the simulator's step
        if self._flown is None or (self._delay == 0 and self._rng is None):
            self._flown = (setpoint.heading_rad, setpoint.speed_m_s, setpoint.altitude_m, u)
            return
        self._queue.append((k, setpoint, u))

    def flown(self, k: int) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray]:
        """(heading, speed, altitude, u) per aircraft at tick k (after the first send)."""
        if self._flown is None:
            raise RuntimeError("Uplink.flown before the first send")
        while self._queue and self._queue[0][0] <= k - self._delay:
            _, sp, u = self._queue.pop(0)
            if self._rng is None:
                self._flown = (sp.heading_rad, sp.speed_m_s, sp.altitude_m, u)
                continue
            got = self._rng.random(self._n) >= self._loss
            h, v, a, uu = self._flown
            self._flown = (
                np.where(got, sp.heading_rad, h),
                np.where(got, sp.speed_m_s, v),
                np.where(got, sp.altitude_m, a),
                np.where(got[:, None], u, uu),
            )
        return self._flown


def simulate(
    scenario: Scenario,
    *,
    seed: int = 0,
    position_noise_m: float = 0.0,
    heading_noise_rad: float = 0.0,
    obs_delay_ticks: int = 0,
    stall_rate_hz: float = 0.0,
    stall_max_s: float = 0.0,
    station_keep: bool = False,
    cmd_loss: float = 0.0,
    cmd_delay_ticks: int = 0,
    progress: Callable[[float], None] | None = None,
) -> Trajectory:
    """Fly `scenario` in fast time, optionally with what the law sees degraded as on the wire.

    The observation model mimics the MAVLink service (robustness checks; all off by default):
    position_noise_m adds seeded Gaussian noise to every observed position (the wire carries
    lat/lon in 1e-7 deg, about 1 cm), heading_noise_rad to every observed heading (course over
    ground from cm/s velocities), and obs_delay_ticks hands the law the state of that many
    control ticks ago predicted to now by flying it through the setpoints sent since, under the
    inner loop the law assumes (the service's prediction of a sample's age,
    kinematics.predict_through_setpoints; on its arc, kinematics.predict_on_arc, while the
    setpoints since the sample are not all known, and for the double integrator, which flies
    u and not the setpoints): the law then sees the prediction's error.
    stall_rate_hz / stall_max_s model a stall of the ground station's host (a loaded or
    virtualised machine: 20-60 ms several times a second were measured on the build VM, 3x
    that in flight time at 3x accelerated time): stalls begin at that mean rate (per flight
    second), each lasting a uniform time up to stall_max_s, during which no control tick runs
    and every aircraft flies its last setpoint (an autopilot holds the last one it was sent).
    station_keep flies an arrived aircraft on under the law until every aircraft has arrived
    (the service's default at the target, GuidanceLaw keep_arrived) instead of freezing it
    where it arrived (D22). cmd_loss is the chance that one aircraft's setpoint of one tick is
    lost on its way (a lossy link): that aircraft flies on the last setpoint it received, as
    an autopilot holds it. cmd_delay_ticks delivers each setpoint that many control ticks
    after the law made it (the link's latency toward the aircraft; nothing predicts across
    it here, where the service predicts each sample to when its setpoint takes effect).
    The truth is what the trajectory records and the contacts are judged on. With every option
    0 the run is the plain one bit for bit; the same options and seed give the same run.
    """
    if not (np.isfinite(position_noise_m) and position_noise_m >= 0.0):
        raise ValueError(f"position_noise_m must be >= 0, got {position_noise_m!r}")
    if not (np.isfinite(heading_noise_rad) and heading_noise_rad >= 0.0):
        raise ValueError(f"heading_noise_rad must be >= 0, got {heading_noise_rad!r}")
    if not (isinstance(obs_delay_ticks, int) and obs_delay_ticks >= 0):
        raise ValueError(f"obs_delay_ticks must be an int >= 0, got {obs_delay_ticks!r}")
    if not (np.isfinite(stall_rate_hz) and stall_rate_hz >= 0.0):
        raise ValueError(f"stall_rate_hz must be >= 0, got {stall_rate_hz!r}")
    if not (np.isfinite(stall_max_s) and stall_max_s >= 0.0):
        raise ValueError(f"stall_max_s must be >= 0, got {stall_max_s!r}")
    if not (np.isfinite(cmd_loss) and 0.0 <= cmd_loss < 1.0):
        raise ValueError(f"cmd_loss must be in [0, 1), got {cmd_loss!r}")
    if not (isinstance(cmd_delay_ticks, int) and cmd_delay_ticks >= 0):
        raise ValueError(f"cmd_delay_ticks must be an int >= 0, got {cmd_delay_ticks!r}")
    rng = np.random.default_rng(seed)
    # the stalls and the losses have their own streams, so adding them leaves the noise
    # draws as they were
    stall_rng = np.random.default_rng([seed, 1]) if stall_rate_hz > 0.0 else None
    loss_rng = np.random.default_rng([seed, 2]) if cmd_loss > 0.0 else None
    af = airframe_limits(scenario)
    law = make_law(scenario, af, keep_arrived=station_keep)
    n = len(scenario.ids)
    control_dt = 1.0 / scenario.control_rate_hz
    substeps = max(1, round(control_dt / scenario.physics_dt_s))
    dt = control_dt / substeps
    ticks = int(np.floor(scenario.duration_s / control_dt + 1e-9)) + 1
    world = ObstacleField(scenario.obstacles.centre, scenario.obstacles.radius)
    d_coll = scenario.params.d_coll_u_m
    alt = np.full(n, scenario.altitude_m)
    plant = PlantState.initial(scenario.start.q, scenario.start.psi, scenario.start.v, alt)
    law_state = law.initial_state(plant.q, 0.0)

    t_s = np.empty(ticks)
    q_s = np.empty((ticks, n, 2))
    psi_s = np.empty((ticks, n))
    v_s = np.empty((ticks, n))
    hdg_s = np.empty((ticks, n))
    spd_s = np.empty((ticks, n))
    gam_s = np.empty((ticks, 2))
    events: list[FlightEvent] = []
    touching_o: set[tuple[int, int]] = set()
    touching_a: set[tuple[int, int]] = set()
    fw = scenario.plant == Plant.FW
    could_touch = _ContactGate(world, d_coll, 2.0 * af.v_max_m_s * control_dt + 1e-6, n)
    # the last obs_delay_ticks + 2 true states (q, psi, v): the law sees the oldest but one,
    # dead-reckoned to now with the course rate from the oldest
    past: list[tuple[np.ndarray, np.ndarray, np.ndarray]] = []
    # (tick, heading, speed) of the setpoints sent, the last obs_delay_ticks + 1 (NaN: not
    # under the law's setpoints that tick, as an arrived aircraft frozen where it is)
    sent_log: list[tuple[int, np.ndarray, np.ndarray]] = []
    held_until = -1  # the last tick of the current host stall
    out = None
    # the setpoints each aircraft flies: out's, or late and some lost (cmd_delay_ticks, cmd_loss)
    uplink = Uplink(n, cmd_delay_ticks, cmd_loss, loss_rng)
    k = 0
    for k in range(ticks):
        t = k * control_dt
        if (
            stall_rng is not None
            and k > held_until
            and k > 0
            and stall_rng.random() < stall_rate_hz * control_dt
        ):
            held_until = k + int(stall_rng.uniform(0.0, stall_max_s) / control_dt)  # whole ticks
        held = out is not None and k <= held_until
        seen, seen_psi, seen_v = plant.q, plant.psi, plant.v
        if obs_delay_ticks:
            past.append((plant.q, plant.psi, plant.v))
            del past[: -obs_delay_ticks - 2]
            at = max(0, len(past) - 1 - obs_delay_ticks)
            seen, seen_psi, seen_v = past[at]
            rate = np.zeros(n)
            if at >= 1:
                rate = np.angle(np.exp(1j * (seen_psi - past[at - 1][1]))) / control_dt
            age = (len(past) - 1 - at) * control_dt
            if age > 0.0 and not fw:
                # the double integrator flies u, not the setpoints: on its arc
                sent = out.setpoint.heading_rad if out is not None else None
                seen, seen_psi = predict_on_arc(seen, seen_psi, seen_v, rate, age, sent)
            elif age > 0.0:
                # as the service: through the setpoints sent since the sample, where all
                # are known; on the arc otherwise (the first ticks)
                del sent_log[: -obs_delay_ticks - 1]
                seen, seen_psi, seen_v = predict_sample(
                    seen, seen_psi, seen_v, rate, np.full(n, age),
                    np.array([(j - k) * control_dt for j, _, _ in sent_log]),
                    np.array([h for _, h, _ in sent_log]).reshape(-1, n),
                    np.array([sp for _, _, sp in sent_log]).reshape(-1, n),
                    scenario.limits, dt,
                    None if out is None else out.setpoint.heading_rad,
                )  # fmt: skip
        if position_noise_m > 0.0:
            seen = seen + rng.normal(0.0, position_noise_m, size=seen.shape)
        if heading_noise_rad > 0.0:
            seen_psi = np.angle(np.exp(1j * (seen_psi + rng.normal(0.0, heading_noise_rad, n))))
        if not held:
            law_state, out = law.tick(law_state, seen, seen_psi, seen_v, scenario.obstacles, t)
            for ev in out.events:
                events.append(FlightEvent(t, ev.aircraft, ev.kind, ev.detail))
            uplink.send(k, out.setpoint, out.u)
        # (what is on its way arrives in a host stall too: only the law stopped)
        sp_h, sp_v, sp_a, sp_u = uplink.flown(k)
        assert out is not None
        flying = ~out.arrived
        if not np.any(flying) or k == ticks - 1:
            moving = flying
        else:
            moving = np.ones(n, dtype=bool) if station_keep else flying
        if obs_delay_ticks and fw and not held:
            sp = out.setpoint
            sent_log.append(
                (
                    k,
                    np.where(moving, sp.heading_rad, np.nan),
                    np.where(moving, sp.speed_m_s, np.nan),
                )
            )
        t_s[k] = t
        q_s[k] = plant.q
        psi_s[k] = plant.psi
        v_s[k] = plant.v
        hdg_s[k] = np.where(moving, out.setpoint.heading_rad, np.nan)
        spd_s[k] = np.where(moving, out.setpoint.speed_m_s, np.nan)
        gam_s[k] = out.diagnostics.q_gamma
        if progress is not None:
            progress(min(1.0, t / scenario.duration_s))
        if not np.any(flying) or k == ticks - 1:
            break
        # contacts can only begin within this period if something is nearer than the
        # distance the fleet can close in one period: skip the per-step check otherwise
        check = bool(touching_o or touching_a) or could_touch(plant.q)
        if fw and not check:
            # no contact can begin: the whole period in one call (bit-identical to the steps)
            plant = fw_steps(
                plant,
                sp_h,
                sp_v,
                sp_a,
                af,
                dt,
                substeps,
                active=moving,
            )
            continue
        for _ in range(substeps):
            if fw:
                plant = fw_step(
                    plant,
                    sp_h,
                    sp_v,
                    sp_a,
                    af,
                    dt,
                    active=moving,
                )
            else:
                plant = di_step(plant, sp_u, af, dt, active=moving)
            if not check:
                continue
            hit = contacts(plant.q, world, d_coll)
            now_o = {(int(a), int(b)) for a, b in hit.obstacle}
            now_a = {(int(a), int(b)) for a, b in hit.aircraft}
            for i, o in sorted(now_o - touching_o):
                events.append(FlightEvent(plant.t, i, "collision", f"obstacle {o}"))
            for i, j in sorted(now_a - touching_a):
                events.append(FlightEvent(plant.t, i, "collision", f"aircraft {j}"))
            touching_o, touching_a = now_o, now_a
    end = k + 1
    if progress is not None:
        progress(1.0)
    return Trajectory(
        ids=scenario.ids,
        t=t_s[:end].copy(),
        q=q_s[:end].copy(),
        psi=psi_s[:end].copy(),
        v=v_s[:end].copy(),
        heading_cmd=hdg_s[:end].copy(),
        speed_cmd=spd_s[:end].copy(),
        gamma=gam_s[:end].copy(),
        arrival_t=law_state.arrival_t.copy(),
        stalls=law_state.stalls.astype(np.int64),
        escapes=law_state.escapes.astype(np.int64),
        events=tuple(events),
    )
