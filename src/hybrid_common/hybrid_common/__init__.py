"""Shared by every node and tool: config and message validation, QoS, stamps, conversions, parameters,
loop timing, the node runner."""
