# Lift motor 1 (front right) dies in a 150 m hover at t = 2 s. The stand-in's failure detector
# sees the rotor pinned at full throttle and makes an emergency transition to FW (three lift
# rotors cannot hold yaw and altitude), then loiters; the summary's "faults" section reports it.
kind: scenario
name: fault_motor_hover
description: "lift motor 1 lost in a 150 m hover"
controller: fxtdo-fxtismc
estimator: ideal
duration_s: 25.0
seed: 1
initial: {mode: rw_hover, altitude_m: 150.0}
reference:
  type: attitude_step               # the trim attitude held (before = after = 0)
  step: {t_step_s: 1.0, before_deg: [0.0, 0.0, 0.0], after_deg: [0.0, 0.0, 0.0]}
link: {mode: inprocess, realtime: false}
faults:
  - {target: lift_1, type: lost, start_s: 2.0}
