# Scenario S1 of the spec (paper Figure 8): three obstacles on the formation's way; the
# formation opens to pass them and is rebuilt before the target.
# Frame: local ENU metres around `origin` (x east, y north). Headings in this file are
# compass degrees (0 = north, 90 = east, clockwise), as autopilots and GCS software show them.
version: 1
name: paper-fig8-obstacles
description: "S1 / Fig. 8: obstacles on the way, formation rebuilt (FW plant, moving reference)"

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

obstacles:                       # known to the guidance service
  - {id: o1, centre: [4.5, 5.2], radius: 1.0}
  - {id: o2, centre: [8.0, 7.2], radius: 1.0}
  - {id: o3, centre: [10.5, 10.0], radius: 1.2}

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
