"""The wire protocol between the orchard-hil host and the chassis (STM32 firmware or emulator).

One DBC file (``orchard.dbc``) defines every message; ``codec`` encodes and decodes them with
code compiled at import from the cantools database of that file (cantools itself stays as the
reference the tests compare against), ``framing`` carries them over a serial byte stream, ``link``
opens a serial port or a CAN bus from one port string. Imported by both ``orchard_hil`` and ``emulator``;
imports neither.
"""
