# The stand-in autopilot besides its attitude law (configs/controllers/): estimator, outer loops
# and modes, allocator, the paper's mission, land detector, and the output channel map shared
# with the link layer. Every key has a default in hitl_bridge/control/*.py; this file states
# the ones a user is most likely to change.
kind: autopilot
estimator: sensors                  # sensors (HITL-like) or ideal (ground truth, as the paper)
guidance:
  transition_fw_airspeed_m_s: 18.0  # paper: forward transition complete at V_a >= 18 m/s
  transition_mc_airspeed_m_s: 8.0   # paper: backward transition complete at V_a < 8 m/s
  back_transition_pitch_max_deg: 2.0  # paper: back-transition pitch reference limited to 2 deg
  cruise_airspeed_m_s: 21.0         # paper
allocator:
  gamma: 1.0e6                      # paper: tau = 1e6
  max_iterations: 100
mission:
  altitude_m: 150.0                 # paper
  cruise_airspeed_m_s: 21.0         # paper
outputs: configs/outputs/standard_vtol.yaml
