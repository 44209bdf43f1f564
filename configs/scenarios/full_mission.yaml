# The paper's full mission (Table 6, Figure 5): RW take-off and climb to 150 m, forward
# transition (complete at V_a >= 18 m/s), FW cruise at 21 m/s with
# phi_d = 10 sin(pi/10 (t - 78)) deg, backward transition (complete at V_a < 8 m/s, pitch
# reference from an airspeed PID limited to 2 deg), RW descent and landing. Ideal state, calm
# air, as the paper's numerical simulation.
kind: scenario
name: full_mission
description: "the paper's full mission, ideal state, calm air"
controller: fxtdo-fxtismc
model: paper                        # the plant of the paper's equations (vehicle model: paper)
estimator: ideal
duration_s: 300.0
seed: 1
initial: {mode: ground}
reference: {type: paper_mission, definition: step}   # the paper's e1 = Theta - Theta_d
link: {mode: inprocess, realtime: false}
