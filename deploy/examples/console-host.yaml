# Two hosts, console side: the MTM-side services as clients of a local zenohd, which
# holds the only network link: an mTLS connection to the robot host's zenohd. Nothing
# here listens on the network. See deploy/README.md ("Two hosts").
#
#   python -m deploy.compose -f deploy/examples/console-host.yaml --set MODE=realtime

version: 1

vars:
  PORT: "7447"              # the local zenohd, 127.0.0.1 only
  MODE: realtime            # must match the robot host
  NAMESPACE: ""
  ZENOHD: zenohd
  ZENOHD_CONFIG: deploy/examples/zenohd-console.json5
  READY_TIMEOUT_S: "60"

namespace: ${NAMESPACE}

zenoh:
  connect: [ "tcp/127.0.0.1:${PORT}" ]

services:
  gateway:
    program: [ "${ZENOHD}", -c, "${ZENOHD_CONFIG}" ]
    ready: { tcp: "tcp/127.0.0.1:${PORT}", timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: always, max_restarts: 10, backoff_s: 1, backoff_max_s: 30 }

  master:
    command: [ master, "--${MODE}", --connect, "tcp/127.0.0.1:${PORT}" ]
    depends_on: [ gateway ]
    ready: { liveliness: master, timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: on-failure, max_restarts: 3, backoff_s: 0.5, backoff_max_s: 5 }

  vf:
    command: [ vf, "--${MODE}", --connect, "tcp/127.0.0.1:${PORT}" ]
    depends_on: [ gateway ]
    ready: { liveliness: vf_engine, timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: on-failure, max_restarts: 3, backoff_s: 0.5, backoff_max_s: 5 }
