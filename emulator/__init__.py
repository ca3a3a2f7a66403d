"""The software chassis: a separate process standing in for the robot's STM32 and GNSS receiver.

Speaks the wire protocol of ``protocols`` on a pty or a CAN bus; never imports ``orchard_hil``.
"""
