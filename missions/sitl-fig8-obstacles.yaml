# Scenario S1 (paper Figure 8) at the scale of a real small fixed-wing aircraft, for PX4 or
# ArduPilot SITL (and the bundled simulator): the paper's geometry times 120 (slots 180 m
# apart, obstacles 120-144 m in radius, the target 2.5 km away) flown at 15 m/s with a
# realistic turn (1.2 g, PX4's default 50 deg bank limit: R = 19 m at 15 m/s).
# `scale:` carries the law's tuning from the paper's toy aircraft to this one
# (guidance/core/scaling.py): lengths x120, times x20, so the reference speed
# v_ref = 2.5 m/s x 120 / 20 = 15 m/s. `limits:` are the airframe's own, not scaled.
# Frame: local ENU metres around `origin` (x east, y north); headings are compass degrees.
version: 1
name: sitl-fig8-obstacles
description: "S1 / Fig. 8 at real scale: 180 m slots, 15 m/s, 1.2 g turns (PX4/ArduPilot SITL)"

origin: {lat_deg: 47.397742, lon_deg: 8.545594, alt_m: 488.0}   # PX4 SITL's default home

# PX4 SITL: instance k listens for an offboard GCS on UDP 14540 + k (`udpin://0.0.0.0:...`
# if the autopilots run elsewhere). For ArduPilot SITL use autopilot: ardupilot and each
# instance's MAVProxy/mavlink-router output (e.g. udpin://0.0.0.0:14550 + k).
aircraft:
  - {id: uav1, role: follower, system_id: 1, url: "udpin://127.0.0.1:14540", autopilot: px4}
  - {id: uav2, role: follower, system_id: 2, url: "udpin://127.0.0.1:14541", autopilot: px4}
  - {id: uav3, role: follower, system_id: 3, url: "udpin://127.0.0.1:14542", autopilot: px4}
  - {id: uav4, role: follower, system_id: 4, url: "udpin://127.0.0.1:14543", autopilot: px4}
  - {id: uav5, role: leader,   system_id: 5, url: "udpin://127.0.0.1:14544", autopilot: px4}

formation:
  leader: uav5
  offsets:
    uav1: [-180.0, 180.0]
    uav2: [-180.0, -180.0]
    uav3: [-360.0, 180.0]
    uav4: [-360.0, -180.0]
  neighbours:
    uav1: [uav2, uav3, uav4, uav5]
    uav2: [uav5]
    uav3: [uav2, uav5]
    uav4: [uav5]
    uav5: []

target: [1800.0, 1800.0]

obstacles:
  - {id: o1, centre: [540.0, 624.0], radius: 120.0}
  - {id: o2, centre: [960.0, 864.0], radius: 120.0}
  - {id: o3, centre: [1260.0, 1200.0], radius: 144.0}

method: ltm-apf
plant: fw
navigation: moving
control_rate_hz: 10                # the dynamics are 20x slower than the paper's; 10 Hz is a radio link's rate
altitude_m: 100.0
duration_s: 480.0

scale:                           # against the paper's toy aircraft (guidance/core/scaling.py)
  length: 120.0
  time: 20.0

limits:                          # the airframe's own (eqs 18-19), in m, m/s, g
  v_min_m_s: 10.0
  v_max_m_s: 22.0
  n_max_g: 1.2
  r_min_m: 41.1                  # v_max^2 / n_max
  a_t_max_m_s2: 3.0
  # heading_tau_s / speed_tau_s (default 0.05 s, the bundled simulator's airframe): set them
  # to your autopilot's response (63 % of a small heading / airspeed step) before flying it
  # on one; the law's setpoint lead and its prediction across the link's latency model it

params: {}                       # LawParams overrides, in this file's units (not scaled)

sim:
  physics_dt_s: 0.05
  speed: 5.0                     # see the paper missions: PX4's offboard loss at 10x
  seed: 0
  start:
    uav1: {x: -60.0, y: 300.0, heading_deg: 45.0, speed_m_s: 15.0}
    uav2: {x: -300.0, y: -60.0, heading_deg: 45.0, speed_m_s: 15.0}
    uav3: {x: -240.0, y: 360.0, heading_deg: 45.0, speed_m_s: 15.0}
    uav4: {x: -480.0, y: -300.0, heading_deg: 45.0, speed_m_s: 15.0}
    uav5: {x: 0.0, y: 0.0, heading_deg: 45.0, speed_m_s: 15.0}
  extra_obstacles: []
