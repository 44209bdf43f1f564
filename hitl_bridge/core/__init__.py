"""The ground both sides stand on: configuration, paths, units and constants, frames and rotations,
geodesy, atmosphere, and the records the plant and the autopilot exchange."""
