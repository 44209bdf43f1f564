"""The vehicle's equations both sides compute with: the packed-array layout of the plant and the
aerodynamic model (the plant integrates it; NDI uses it as its model term)."""
