# Scenario S3 of the spec (paper Figure 10), fixed-wing version: the same concave cup of
# three obstacles as paper-fig10-local-minimum.yaml, flown by the fixed-wing model with the
# moving reference (the configuration that flies over MAVLink). A fixed-wing cannot stall
# in the cup: the conventional APF collides or misses; LTM-APF avoids the cup (avoidance
# episode E1, escape E2) and arrives.
# Acceptance (spec 6, S3 FW-m): `apf` must fail (>= 1 collision or non-arrival); `ltm-apf`:
# all arrive by 15 s, clearance >= m_s, separation >= d_coll_u.
# Frame: local ENU metres around `origin` (x east, y north). Headings in this file are
# compass degrees (0 = north, 90 = east, clockwise), as autopilots and GCS software show them.
version: 1
name: paper-fig10-local-minimum-fw
description: "S3 / Fig. 10: local minimum in a concave cup (FW-m)"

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

# a cup opening toward the start; the limit circles overlap
obstacles:                       # known to the guidance service
  - {id: o1, centre: [6.364, 6.364], radius: 0.8}   # apex, on the course at along 9 m
  - {id: o2, centre: [4.525, 6.788], radius: 0.8}   # arm at along 8 m, lateral +1.6 m (left)
  - {id: o3, centre: [6.788, 4.525], radius: 0.8}   # arm at along 8 m, lateral -1.6 m (right)

method: ltm-apf                  # ltm-apf (default) | ltm-literal | apf
plant: fw                        # fw | di
navigation: moving               # moving | static (spec D5)
control_rate_hz: 20
altitude_m: 50.0                 # above origin; the law itself is 2-D
duration_s: 40.0

limits:                          # fixed-wing limits, eqs 18-19
  r_min_m: 0.5
  n_max_g: 10.0
  v_min_m_s: 1.0
  v_max_m_s: 7.0
  a_t_max_m_s2: 5.0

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
