# In FW cruise (21 m/s, 150 m, noisy sensors through the estimator) the pitot's differential
# pressure starts to drift up by 0.3 hPa/s at t = 5 s: the reading climbs, an airspeed loop that
# believes it throttles the pusher back. The stand-in's airspeed check (PX4's ASPD_DO_CHECKS
# innovation test against the ground speed) declares it invalid and flies on synthetic airspeed.
kind: scenario
name: fault_airspeed_fw
description: "airspeed sensor drifting in FW cruise"
controller: fxtdo-fxtismc
estimator: sensors
duration_s: 40.0
seed: 1
initial: {mode: fw_cruise, altitude_m: 150.0, airspeed_m_s: 21.0}
reference:
  type: attitude_step               # the trim attitude held (before = after = 0)
  step: {t_step_s: 1.0, before_deg: [0.0, 0.0, 0.0], after_deg: [0.0, 0.0, 0.0]}
link: {mode: inprocess, realtime: false}
faults:
  - {target: airspeed, type: drift, drift_hpa_per_s: 0.3, start_s: 5.0}
