"""The software chassis: a separate process standing in for the robot's STM32 and GNSS receiver.

Speaks the wire protocol of ``protocols`` on a pty or a CAN bus; never imports ``orchard_hil``.

- ``python3 -m emulator --config SCENARIO.toml [--link serial|can|socketcand] [--duration S]
  [--truth PATH.mcap] [fault options]`` serves it in real time (``emulator.server``) and prints one
  line per port, then ``ready``.
- ``emulator.world.World(config)`` is the same robot on a simulated clock, with no I/O: ``receive``
  host messages, ``step(dt)``, collect ``outputs()``, read ``truth``.

Modules: ``config`` (the ``[emulator]`` table), ``physics`` (skid-steer model, docs/CONTROL_LAW.md Eq. 1, 6,
12), ``firmware`` (modes, watchdog, limits, telemetry schedule), ``sensors`` (encoders, IMU),
``nmea`` and ``gnss`` (the RTK receiver), ``faults`` (wire faults), ``truth`` (ground-truth MCAP),
``pacing`` (the fixed-rate tick), ``server`` (the real-time loop).
"""
