"""The autopilot side of the wire: the stand-in as a MAVLink vehicle (simulator peer, ground-
station server, failure injection)."""
