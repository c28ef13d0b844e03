"""Tests that need a real SocketCAN ``vcan0`` (run them with ``tools/vcan-vm``)."""
