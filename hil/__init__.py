"""The HIL bench: plant and controller over a bus, faults, recording, evaluation, latency."""
