"""The simulated hardware: everything that stands in for a real rig, on the top floor.

Holds the frame renderer and the synthetic camera (plugged into the rig path as the ``sim``
camera), the simulated device on a pseudo-terminal (``device_sim``, Python and AVR backends), the
reference firmware on simavr (``avr``, ``avr_device``), the world-state file the device publishes,
and the demo (``ballplate-demo``). It may import every other room; nothing imports it except tests
and the commands of this room (docs/architecture.md).
"""
