# The HITL-like full mission (Table 7): the same mission flown through the noisy sensors and
# the stand-in's estimator, with the link over real TCP sockets between two processes
# (hitl-bridge sitl + hitl-bridge autopilot), paced in real time.
kind: scenario
name: hitl_mission
description: "full mission, noisy sensors through the estimator, TCP link, real time"
controller: fxtdo-fxtismc
model: paper                        # the plant of the paper's equations (vehicle model: paper)
estimator: sensors
duration_s: 300.0
seed: 1
initial: {mode: ground}
reference: {type: paper_mission, definition: step}   # the paper's e1 = Theta - Theta_d
link: {mode: tcp, realtime: true}
