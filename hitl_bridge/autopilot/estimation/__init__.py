"""State estimation from the sensors alone."""
