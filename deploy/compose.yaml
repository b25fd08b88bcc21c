# passive-vf on one host: the simulated dVRK and the four services, one process each.
#
#   pvf up                                   # lockstep, default scenario, port 7447
#   pvf up --realtime --port 7450 --duration 30
#   python -m deploy.compose --set PORT=7450 --set DURATION=1.5 --until sim
#
# Schema: deploy/config.py (ComposeConfig). Variables: ${NAME}, ${NAME:-default},
# ${NAME:+alt}, $$; list items that end up empty are dropped (optional arguments).

version: 1

vars:                       # defaults; the command line overrides them (--set NAME=VALUE)
  HOST: 127.0.0.1           # loopback: plain tcp elsewhere is refused (deploy/README.md)
  PORT: "7447"
  ROUTER: tcp/${HOST}:${PORT}
  SCENARIO: default         # built-in name or a scenario YAML file
  MODE: lockstep            # lockstep | realtime
  DURATION: ""              # [s]; empty: the scenario's own duration
  NAMESPACE: ""             # key namespace; empty: the dVRK's own topic names
  READY_TIMEOUT_S: "60"
  # SCHED_FIFO priorities (1-99; root or `ulimit -r`), as the dVRK runs its 1 kHz loops;
  # empty: the normal scheduler. The simulator stands in for the arms' controllers: by
  # default at the services' priority (never below them); best one above (pvf/realtime.py
  # has the measured effect).
  RT_PRIORITY: ""
  SIM_RT_PRIORITY: "${RT_PRIORITY}"

namespace: ${NAMESPACE}

zenoh:                      # the supervisor's client session, watching pvf/alive/*
  connect: [ "${ROUTER}" ]

env:                        # for every service (the supervisor adds PVF_NAMESPACE)
  PYTHONUNBUFFERED: "1"     # line-by-line logs through the pipes

services:
  # The simulator is the Zenoh router the others connect to, so it starts first. It is
  # not restarted: a new simulator would be a new experiment, not the same run.
  sim:
    command: [ sim, --scenario, "${SCENARIO}", "--${MODE}", --listen, "${ROUTER}",
               --require, "master,slave,trocar_sensor,vf_engine",
               "${DURATION:+--duration}", "${DURATION}",
               "${SIM_RT_PRIORITY:+--rt-priority}", "${SIM_RT_PRIORITY}" ]
    ready: { liveliness: sim, timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: "no" }
    one_shot: true          # it ends, exit 0, once its duration is up: a success

  master:
    command: [ master, "--${MODE}", --connect, "${ROUTER}",
               "${RT_PRIORITY:+--rt-priority}", "${RT_PRIORITY}" ]
    depends_on: [ sim ]
    ready: { liveliness: master, timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: on-failure, max_restarts: 3, backoff_s: 0.5, backoff_max_s: 5 }

  slave:
    # The arms' registration R_sm comes from the simulated scenario.
    command: [ slave, "--${MODE}", --scenario, "${SCENARIO}", --connect, "${ROUTER}",
               "${RT_PRIORITY:+--rt-priority}", "${RT_PRIORITY}" ]
    depends_on: [ sim ]
    ready: { liveliness: slave, timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: on-failure, max_restarts: 3, backoff_s: 0.5, backoff_max_s: 5 }

  trocar:
    command: [ trocar, "--${MODE}", --connect, "${ROUTER}",
               "${RT_PRIORITY:+--rt-priority}", "${RT_PRIORITY}" ]
    depends_on: [ sim ]
    ready: { liveliness: trocar_sensor, timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: on-failure, max_restarts: 3, backoff_s: 0.5, backoff_max_s: 5 }

  vf:
    command: [ vf, "--${MODE}", --connect, "${ROUTER}",
               "${RT_PRIORITY:+--rt-priority}", "${RT_PRIORITY}" ]
    depends_on: [ sim ]
    ready: { liveliness: vf_engine, timeout_s: "${READY_TIMEOUT_S}" }
    restart: { policy: on-failure, max_restarts: 3, backoff_s: 0.5, backoff_max_s: 5 }
