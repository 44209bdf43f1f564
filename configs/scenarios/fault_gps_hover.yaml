# GPS lost (no HIL_GPS any more) in a 30 m hover at t = 3 s, noisy sensors through the
# estimator. After the estimator's GPS timeout and COM_POS_FS_DELAY the stand-in descends with a
# level attitude (PX4's Descend) and lands where it is.
kind: scenario
name: fault_gps_hover
description: "GPS lost in a 30 m hover"
controller: fxtdo-fxtismc
estimator: sensors
duration_s: 40.0
seed: 1
initial: {mode: rw_hover, altitude_m: 30.0}
reference:
  type: attitude_step               # the trim attitude held (before = after = 0)
  step: {t_step_s: 1.0, before_deg: [0.0, 0.0, 0.0], after_deg: [0.0, 0.0, 0.0]}
link: {mode: inprocess, realtime: false}
faults:
  - {target: gps, type: dropout, start_s: 3.0}
