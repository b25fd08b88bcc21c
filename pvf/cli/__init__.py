"""The ``pvf`` command line."""
