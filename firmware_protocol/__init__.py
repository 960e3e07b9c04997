"""The host <-> microcontroller servo link.

Holds the wire spec (``PROTOCOL.md``), the pure codec (COBS, CRC-16/CCITT-FALSE, message packing),
the incremental stream decoder, the pyserial host client, the reference C firmware and the
simulated device on a pseudo-terminal. The codec and client import only the standard library,
numpy and pyserial; the simulated device (the ``device_sim`` package) may import ``sim``
(lazily) and the config helpers ``deploy.fielddoc`` and ``deploy.validation`` (standard library
only).
"""
