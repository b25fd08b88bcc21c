# Two hosts, robot side: the simulated dVRK (its own router, loopback only), the
# patient-side services, and zenohd as the only door to the network: mutual TLS, and an
# access-control list that lets the console host publish only what a console publishes.
# See deploy/README.md ("Two hosts"). Start the console host first.
#
#   python -m deploy.compose -f deploy/examples/robot-host.yaml --set MODE=realtime

version: 1

vars:
  PORT: "7447"              # the simulator's router: 127.0.0.1 only
  SCENARIO: default
  MODE: realtime            # lockstep works too, paced by the slowest network hop
  DURATION: ""
  NAMESPACE: ""
  ZENOHD: zenohd            # the Zenoh router binary (eclipse-zenoh/zenoh releases)
  ZENOHD_CONFIG: deploy/examples/zenohd-robot.json5
  READY_TIMEOUT_S: "60"

namespace: ${NAMESPACE}

zenoh:
  connect: [ "tcp/127.0.0.1:${PORT}" ]

services:
  sim:
    # Waits (30 s) for the console host's master and vf_engine tokens, through zenohd.
    command: [ sim, --scenario, "${SCENARIO}", "--${MODE}", --listen, "tcp/127.0.0.1:${PORT}",
               --require, "master,slave,trocar_sensor,vf_engine",
               "${DURATION:+--duration}", "${DURATION}" ]
    ready: { liveliness: sim, timeout_s: "${READY_TIMEOUT_S}" }
    restart: "no"
    one_shot: true      # ends with its duration: a success

  gateway:
    # Connects to the simulator's router on loopback; listens on tls/<this host>:7448.
    program: [ "${ZENOHD}", -c, "${ZENOHD_CONFIG}" ]
    depends_on: [ sim ]
    restart: { policy: always, max_restarts: 10, backoff_s: 1, backoff_max_s: 30 }

  slave:
    command: [ slave, "--${MODE}", --scenario, "${SCENARIO}", --connect, "tcp/127.0.0.1:${PORT}" ]
    depends_on: [ sim ]
    ready: { liveliness: slave, timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: on-failure, max_restarts: 3, backoff_s: 0.5, backoff_max_s: 5 }

  trocar:
    command: [ trocar, "--${MODE}", --connect, "tcp/127.0.0.1:${PORT}" ]
    depends_on: [ sim ]
    ready: { liveliness: trocar_sensor, timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: on-failure, max_restarts: 3, backoff_s: 0.5, backoff_max_s: 5 }

  watchdog:
    # On the robot's side of the link: holds an arm (CRTK hold) whose command stream stops
    # for 30 ms, or whose producer's liveliness token goes (a crashed master, a cut link);
    # the dVRK itself keeps applying its last command. For MODE=realtime: a lockstep
    # simulator counts its holds but does not apply them (a slow hop pauses lockstep
    # commands for longer than 30 ms, and it waits for them anyway).
    command: [ watchdog, --connect, "tcp/127.0.0.1:${PORT}" ]
    depends_on: [ sim ]
    ready: { liveliness: watchdog, timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: always, max_restarts: 10, backoff_s: 0.5, backoff_max_s: 5 }
