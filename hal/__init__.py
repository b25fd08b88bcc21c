"""Hardware abstraction layer: device roles (arm, force sensor, pedals, clock) and backends."""
