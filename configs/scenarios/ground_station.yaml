# Interactive: the vehicle on the ground at home, in real time, waiting for a ground station
# (QGroundControl on UDP 14550, MAVSDK/MAVROS on UDP 14540, as PX4 SITL) until Ctrl-C or
# SIGTERM. Fly it from QGroundControl (arm, take off, transition, missions, land) or from a
# MAVSDK script written for PX4 SITL (udpin://0.0.0.0:14540). duration_s is only an upper bound.
kind: scenario
name: ground_station
description: "on the ground at home, real time, commanded by a ground station"
controller: fxtdo-fxtismc
estimator: ideal                    # the truth-fed estimator (sensors: the HITL-like one)
duration_s: 36000.0                 # upper bound (10 h of sim time); Ctrl-C ends it earlier
seed: 1
initial: {mode: ground}
reference: {type: ground_station}
link: {mode: inprocess, realtime: true}
