"""Run the passive-vf services as separate processes (``deploy/compose.yaml``).

- :mod:`deploy.config`: the typed compose file (pydantic) and its start order.
- :mod:`deploy.substitute`: ``${VAR}`` substitution from the command line.
- :mod:`deploy.supervisor`: spawn, readiness, restarts, clean stop, no orphans.
- :mod:`deploy.compose`: the entry point (``python -m deploy.compose`` or ``pvf up``).
"""
