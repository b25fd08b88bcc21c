"""VF engine: fixture geometry, nearest point, adaptation, shaping and the energy tank.

Everything in this package is pure numerics (numpy/scipy in, numpy out): no clocks,
no I/O, no Zenoh, no MuJoCo. The Zenoh node around it lives in ``node.py``.
"""
