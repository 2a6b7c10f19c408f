"""oisac: optical integrated sensing and communication for cooperative mobile robots."""
