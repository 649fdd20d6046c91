"""The digital-twin boiler: a simulated coal-fired unit under its base control."""
