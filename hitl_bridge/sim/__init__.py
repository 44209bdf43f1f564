"""The plant: rigid body, propulsion, ground contact, wind, sensors, battery and faults composed
by :mod:`.plant`, its trim points, and ``hitl-bridge plant-demo``."""
