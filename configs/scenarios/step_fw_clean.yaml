# The paper's attitude step (Table 3, Figures 3-4): Θ_d = 0 before 2 s, [3, 3, 3] deg after
# (relative to the trim attitude), 10 s, FW cruise at 21 m/s, no disturbance.
# In FW the yaw reference comes from the coordinated turn (paper Section 4.1).
kind: scenario
name: step_fw_clean
description: "3 deg attitude step, FW cruise at 21 m/s, no disturbance"
controller: fxtdo-fxtismc
model: paper                        # the plant of the paper's equations (vehicle model: paper)
estimator: ideal                    # the paper's numerical simulations use the true state
duration_s: 10.0
seed: 1
initial: {mode: fw_cruise, altitude_m: 150.0, airspeed_m_s: 21.0}
reference:
  type: attitude_step
  step: {t_step_s: 2.0, before_deg: [0.0, 0.0, 0.0], after_deg: [3.0, 3.0, 3.0]}
  definition: step                  # the paper's e1 = Theta - Theta_d, Theta_d the raw step
disturbances: {disturbance_moment: false, coefficient_uncertainty: false, dryden: false, gust: false}
link: {mode: inprocess, realtime: false}
