"""The host <-> microcontroller servo link (floor 1).

Holds the wire spec (``PROTOCOL.md``), the pure codec (COBS, CRC-16/CCITT-FALSE, message packing),
the incremental stream decoder, the pyserial host client, port discovery, the test vectors and the
reference C firmware (``firmware/``). Imports only the ground floor, the standard library, numpy
and pyserial. The simulated device that speaks this protocol lives in
:mod:`ballplate.simulated.device_sim`.
"""
