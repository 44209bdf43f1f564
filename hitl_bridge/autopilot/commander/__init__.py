"""Flight modes, arming, landing detection, missions, geofence, failsafes."""
