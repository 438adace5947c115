"""Shared contracts: bus messages, key expressions, the serial protocol and its codec."""
