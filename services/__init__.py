"""The four passive-vf services: each a pure step core plus a thin Zenoh node."""
