"""The stand-in's flight software: attitude laws, estimation, commander, guidance, allocation, and
the autopilot that chains them."""
