"""The simulator side of the wire: the lockstep and real-time bridges, forwarding, PX4 parameters
and launching PX4 SITL."""
