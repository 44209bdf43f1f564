# A faults file for `hitl-bridge sitl --faults FILE` (plant faults) and `hitl-bridge hitl
# --faults FILE` (plant and link faults). Times are the plant's sim time in seconds (in SITL the
# lockstep clock from PX4's connection; a PX4 restart replays the schedule from 0). The same
# entries go under `faults:` in a scenario (hitl_bridge/sim/faults.py lists the models).
kind: faults
faults:
  - {target: lift_1, type: degraded, thrust_factor: 0.5, start_s: 60.0, end_s: 90.0}
  - {target: airspeed, type: drift, drift_hpa_per_s: 0.3, start_s: 120.0}
  - {target: gps, type: dropout, start_s: 200.0, end_s: 230.0}
  - {target: battery, type: cell_failure, cells_lost: 1, start_s: 250.0}
# real-time HITL link only: each sent frame lost with probability `loss`, the rest (and the
# received bytes) held back by delay + U(0, jitter)
link: {delay_ms: 20.0, jitter_ms: 10.0, loss: 0.01, start_s: 30.0, end_s: 60.0, seed: 1}
