# docker compose -f docker/compose.yaml up --build
#   broker (eclipse-mosquitto), the bundled simulator, and the service flying a mission with
#   the MQTT bridge on. Watch it from the host:
#   mosquitto_sub -h localhost -t 'ltm-guidance/#' -v
#   and steer it:
#   mosquitto_pub -h localhost -t ltm-guidance/cmd \
#     -m '{"schema_version": 1, "command_id": "op-1", "command": "pause"}'
# COMPOSE_PROFILES=px4 docker compose -f docker/compose.yaml up
#   the same with PX4 SITL in place of the bundled simulator (see the px4 service below).
# The default profile comes from docker/.env (COMPOSE_PROFILES=sim).
name: ltm-guidance

x-image: &image
  image: ltm-guidance:latest
  build:
    context: ..
    dockerfile: docker/Dockerfile

services:
  broker:
    image: eclipse-mosquitto:2
    volumes:
      - ./mosquitto.conf:/mosquitto/config/mosquitto.conf:ro
    ports:
      - "1883:1883"   # MQTT
      - "9001:9001"   # MQTT over WebSockets
    healthcheck:
      test: ["CMD", "mosquitto_sub", "-t", "$$SYS/broker/uptime", "-C", "1", "-W", "3"]
      interval: 5s
      timeout: 5s
      retries: 10

  # The bundled simulator: one process, every aircraft of the mission. Each simulated
  # aircraft sends to 127.0.0.1:PORT of the mission's `udpin://127.0.0.1:PORT` URL, which
  # is why the service shares this container's network namespace (network_mode below).
  sim:
    <<: *image
    profiles: ["sim"]
    entrypoint: ["vehicle-sim"]
    command:
      - --mission
      - /opt/ltm-guidance/missions/${MISSION:-paper-fig8-obstacles.yaml}
      - --speed
      - "${SIM_SPEED:-1}"

  guidance:
    <<: *image
    profiles: ["sim"]
    network_mode: "service:sim"
    depends_on:
      broker:
        condition: service_healthy
      sim:
        condition: service_started
    volumes:
      - guidance-out:/home/guidance/out
    command:
      - fly
      - /opt/ltm-guidance/missions/${MISSION:-paper-fig8-obstacles.yaml}
      - --speed
      - "${SIM_SPEED:-1}"
      - --mqtt
      - mqtt://broker:1883
      - --no-live
      - --out
      - /home/guidance/out

  # PX4 SITL instead of the bundled simulator, for users who have a PX4 SITL image that
  # runs one fixed-wing instance per aircraft of the mission (PX4's multi-vehicle SITL:
  # instance i sends its offboard MAVLink to 127.0.0.1:14540+i, the mission's udpin URLs).
  # Not part of this repository and not tested here: set PX4_SITL_IMAGE, and add the
  # `command:` your image needs to start that many instances.
  px4:
    profiles: ["px4"]
    image: ${PX4_SITL_IMAGE:-px4-sitl-fixedwing:local}

  guidance-px4:
    <<: *image
    profiles: ["px4"]
    network_mode: "service:px4"
    depends_on:
      broker:
        condition: service_healthy
      px4:
        condition: service_started
    volumes:
      - guidance-out:/home/guidance/out
    command:
      - fly
      - /opt/ltm-guidance/missions/${MISSION:-paper-fig8-obstacles.yaml}
      - --mqtt
      - mqtt://broker:1883
      - --no-live
      - --out
      - /home/guidance/out

volumes:
  guidance-out: {}   # records of the flights (metrics.json, trajectories.csv, plots, .tlog)
