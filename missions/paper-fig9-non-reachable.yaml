# Scenario S2 of the spec (paper Figure 9): goal near an obstacle ("GNRON", non-reachable).
# One obstacle lies just beyond the leader's slot g_5 = (15, 15) on the approach line: the
# slot is 0.15 m outside the obstacle's limit-safety circle and inside its repulsion domain,
# so the conventional APF stalls short of it (a local equilibrium of attraction and
# repulsion) while LTM-APF's NR escape (spec E3) lets the leader in.
# Judged on the double integrator with a static reference (spec D23: a fixed-wing cannot be
# stopped by repulsion; it passes through or collides). Acceptance (spec 6, S2): `apf` must
# fail (leader not arrived in 40 s, stuck flag set, final distance >= 0.6 m); `ltm-apf` gets
# the leader in by 20 s after >= 1 NR escape with clearance >= m_s.
# The spec reports the FW-m run only: `guidance simulate missions/paper-fig9-non-reachable.yaml
# --plant fw --navigation moving`.
# Frame: local ENU metres around `origin` (x east, y north). Headings in this file are
# compass degrees (0 = north, 90 = east, clockwise), as autopilots and GCS software show them.
version: 1
name: paper-fig9-non-reachable
description: "S2 / Fig. 9: non-reachable goal next to an obstacle (DI-s)"

origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}   # PX4 SITL's default home

aircraft:
  - {id: uav1, role: follower, system_id: 1, url: "udpin://127.0.0.1:14540", autopilot: px4}
  - {id: uav2, role: follower, system_id: 2, url: "udpin://127.0.0.1:14541", autopilot: px4}
  - {id: uav3, role: follower, system_id: 3, url: "udpin://127.0.0.1:14542", autopilot: px4}
  - {id: uav4, role: follower, system_id: 4, url: "udpin://127.0.0.1:14543", autopilot: px4}
  - {id: uav5, role: leader,   system_id: 5, url: "udpin://127.0.0.1:14544", autopilot: px4}

formation:
  leader: uav5
  # desired offsets eps_i from the virtual point (paper Fig. 6); the leader's is 0
  offsets:
    uav1: [-1.5, 1.5]
    uav2: [-1.5, -1.5]
    uav3: [-3.0, 1.5]
    uav4: [-3.0, -1.5]
  # adjacency as in the paper's A: each aircraft listens to these (a_ij = 1, spec D1)
  neighbours:
    uav1: [uav2, uav3, uav4, uav5]
    uav2: [uav5]
    uav3: [uav2, uav5]
    uav4: [uav5]
    uav5: []

target: [15.0, 15.0]

# on the approach line: the slot g_5 is 0.15 m outside the limit circle
obstacles:                       # known to the guidance service
  - {id: o1, centre: [15.990, 15.990], radius: 1.0}   # just beyond the leader's slot (15, 15)

method: ltm-apf                  # ltm-apf (default) | ltm-literal | apf
plant: di                        # fw | di
navigation: static               # moving | static (spec D5)
control_rate_hz: 20
altitude_m: 50.0                 # above origin; the law itself is 2-D
duration_s: 40.0

limits:                          # fixed-wing limits, eqs 18-19
  r_min_m: 0.5
  n_max_g: 10.0
  v_min_m_s: 1.0
  v_max_m_s: 7.0
  a_t_max_m_s2: 5.0
  a_di_m_s2: 20.0                # |u| bound of the double integrator (eq 17)

params:                          # any field of guidance.core.params.LawParams
  delta: 0.45
  k_p: [0.3, 0.5, 0.1]

sim:                             # read by vehicle_sim (and by `guidance simulate`)
  physics_dt_s: 0.01
  speed: 5.0                     # accelerated time factor for vehicle-sim (PX4 leaves OFFBOARD
                                 # after 1 s of vehicle time without a setpoint: at 10x a
                                 # 0.1 s stall of the service's loop, seen in ~1 demo in 6)
  seed: 0
  start:                         # heading: compass degrees
    uav1: {x: -0.5, y: 2.5, heading_deg: 45.0, speed_m_s: 2.5}
    uav2: {x: -2.5, y: -0.5, heading_deg: 45.0, speed_m_s: 2.5}
    uav3: {x: -2.0, y: 3.0, heading_deg: 45.0, speed_m_s: 2.5}
    uav4: {x: -4.0, y: -2.5, heading_deg: 45.0, speed_m_s: 2.5}
    uav5: {x: 0.0, y: 0.0, heading_deg: 45.0, speed_m_s: 2.5}
  # obstacles: the simulator's world uses the mission's obstacles plus these unknown ones
  extra_obstacles: []
