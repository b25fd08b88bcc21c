"""Run the passive-vf services as separate processes (``deploy/compose.yaml``).

- :mod:`deploy.config`: the typed compose file (pydantic) and its start order.
- :mod:`deploy.substitute`: ``${VAR}`` substitution from the command line.
- :mod:`deploy.supervisor`: the loop: spawn, readiness, restarts, clean stop, no orphans;
  :mod:`deploy.service_run` is one service's process (launch, log prefixing, liveness
  probe) and :mod:`deploy.stopping` the signal handling and the orderly stop.
- :mod:`deploy.compose`: the entry point (``python -m deploy.compose`` or ``pvf up``).
"""
