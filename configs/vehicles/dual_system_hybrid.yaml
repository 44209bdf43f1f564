# The dual-system hybrid UAV (quadplane: four lift rotors, one pusher, aileron, A-tail).
# The paper's own parameters (its ref. [59]) are not public. This is the public 11 kg set of the
# BYU vtolsim "Anaconda" quadplane (byu-magicc/vtolsim, parameters/anaconda_parameters.py), whose
# aerodynamics are Beard & McLain's Aerosonde (randybeard/mavsim_public,
# mavsim_python/parameters/aerosonde_parameters.py). See ../shared/VEHICLE.md.
kind: vehicle
name: dual_system_hybrid
mass_kg: 11.0                       # vtolsim Anaconda
inertia:                            # vtolsim / Aerosonde, body FRD
  jxx_kg_m2: 0.8244
  jyy_kg_m2: 1.135
  jzz_kg_m2: 1.759
  jxz_kg_m2: 0.1204

aero:
  wing_area_m2: 0.55                # Aerosonde S
  span_m: 2.8956                    # Aerosonde b
  chord_m: 0.18994                  # Aerosonde c-bar
  stall_blend_m: 50.0               # Aerosonde sigmoid M
  stall_alpha0_rad: 0.47            # vtolsim overwrites Aerosonde's 15 deg with 0.47 rad
  # choice: rate terms divide by V_a; below 1 m/s they are dropped (hover) instead of
  # dividing by ~0. At 1 m/s q-bar is 0.6 Pa, so the dropped moments are < 0.01 N m.
  rate_terms_min_airspeed_m_s: 1.0
  C_L_0: 0.23                       # Aerosonde
  C_L_alpha: 5.61                   # Aerosonde
  C_L_q: 7.95                       # Aerosonde
  C_L_delta_e: 0.13                 # Aerosonde sign (vtolsim flips it for its own convention)
  # Drag form (choice): the parabolic polar C_D = C_D_p + (C_L0 + C_La a)^2 / (pi e AR) with
  # e = 0.9, AR = b^2/S = 15.24, expanded to C_D_0 + C_D_alpha a + C_D_alpha2 a^2, keeping the
  # Aerosonde parasitic drag 0.043: induced drag then grows with lift squared, which the linear
  # form (C_D_alpha = 0.03) misses at the large alpha of transition. 0.043 + 0.0012 = 0.0442.
  C_D_0: 0.0442
  C_D_alpha: 0.0599                 # derived from the polar (VEHICLE.md)
  C_D_alpha2: 0.730                 # derived from the polar (VEHICLE.md)
  C_D_q: 0.0                        # Aerosonde
  C_D_delta_e: 0.0135               # Aerosonde, applied to |delta_e|
  C_m_0: 0.0135                     # Aerosonde
  C_m_alpha: -2.74                  # Aerosonde
  C_m_q: -38.21                     # Aerosonde
  C_m_delta_e: -0.99                # Aerosonde
  C_Y_0: 0.0                        # Aerosonde
  C_Y_beta: -0.98                   # Aerosonde
  C_Y_p: 0.0                        # Aerosonde
  C_Y_r: 0.0                        # Aerosonde
  C_Y_delta_a: 0.075                # Aerosonde
  C_Y_delta_r: 0.19                 # Aerosonde
  C_ell_0: 0.0                      # Aerosonde
  C_ell_beta: -0.13                 # Aerosonde
  C_ell_p: -0.51                    # Aerosonde
  C_ell_r: 0.25                     # Aerosonde
  C_ell_delta_a: 0.17               # Aerosonde
  C_ell_delta_r: 0.0024             # Aerosonde
  C_n_0: 0.0                        # Aerosonde
  C_n_beta: 0.073                   # Aerosonde
  C_n_p: 0.069                      # Aerosonde (as listed in VEHICLE.md)
  C_n_r: -0.095                     # Aerosonde
  C_n_delta_a: -0.011               # Aerosonde
  C_n_delta_r: -0.069               # Aerosonde

propulsion:
  # 20 in (0.508 m) propellers on KV145 motors at 12S (vtolsim). Static coefficients derived
  # from vtolsim's C_T(J), C_Q(J) at J = 0: c_T = rho D^4 C_T0 / (4 pi^2), c_M = rho D^5 C_Q0 /
  # (4 pi^2) at sea level (VEHICLE.md). Max speed ~650 rad/s gives ~84.6 N per rotor.
  lift_motor:
    c_t_n_per_rad_s2: 2.00e-4       # derived (VEHICLE.md)
    c_m_nm_per_rad_s2: 5.68e-6      # derived (VEHICLE.md); c_M / c_T = 0.0284 m
    k_m_rad_s: 650.0                # derived: full throttle -> 650 rad/s (12S, KV145, loaded)
    k_b_rad_s: 0.0                  # choice: a zero command stops the rotor (PX4 sends 0 disarmed)
    tau_up_s: 0.0125                # PX4 Gazebo standard_vtol
    tau_down_s: 0.025               # PX4 Gazebo standard_vtol
  lift_rotors:                      # PX4 quad-X order, at (+-0.5, +-0.5, 0) m (vtolsim)
    - {position_frd_m: [0.5, 0.5, 0.0], spin: ccw}     # 1 front-right
    - {position_frd_m: [-0.5, -0.5, 0.0], spin: ccw}   # 2 rear-left
    - {position_frd_m: [0.5, -0.5, 0.0], spin: cw}     # 3 front-left
    - {position_frd_m: [-0.5, 0.5, 0.0], spin: cw}     # 4 rear-right
  pusher_motor:                     # same propeller and motor as the lift rotors (vtolsim)
    c_t_n_per_rad_s2: 2.00e-4
    c_m_nm_per_rad_s2: 5.68e-6
    k_m_rad_s: 650.0
    k_b_rad_s: 0.0
    tau_up_s: 0.0125
    tau_down_s: 0.025
  pusher: {position_frd_m: [-0.3, 0.0, 0.0], spin: cw}  # vtolsim; spin seen from behind
  # Optional (not the paper's model, so off): thrust from the propeller's C_T(J) curve, which
  # falls with the inflow (forward flight for the pusher, climb for the lift rotors). To fly
  # it, add to lift_motor and/or pusher_motor:
  #   propeller_diameter_m: 0.508                          # 20 in (vtolsim)
  #   thrust_coefficients_j: [0.09357, -0.06044, -0.1079]  # C_T0, C_T1, C_T2 (vtolsim)
  # The paper's full mission then cruises at 21 m/s on throttle 0.68 instead of 0.32,
  # and its forward transition takes 3.12 s instead of 2.54 s (the paper: 3.456 s).

surfaces:
  # Deflection (choice): +-30 deg, as PX4's Gazebo standard VTOL. ArduPilot's SIM_Plane uses
  # +-20 deg, but the Aerosonde coefficients trim at 21 m/s with delta_e = -15 deg (alpha 5.75
  # deg), and on an A-tail each ruddervator carries elevator and rudder together: +-20 deg would
  # leave 5 deg for pitch and yaw control combined.
  # Rate (choice): no public figure; hobby servos manage 300-600 deg/s, we take the slow end,
  # 300 deg/s (0.10 s per 60 deg at 5 V), so the allocator's rate limits bind as a real servo's
  # would.
  aileron: {max_deflection_deg: 30.0, max_rate_deg_s: 300.0}
  ruddervator_right: {max_deflection_deg: 30.0, max_rate_deg_s: 300.0}
  ruddervator_left: {max_deflection_deg: 30.0, max_rate_deg_s: 300.0}

ground:
  # choice: four gear points 0.25 m below the centre of mass under the booms. Stiffness gives a
  # 5 mm static deflection (m g / 4 / 0.005 m); damping makes the vertical mode critically
  # damped (2 sqrt(4 k m) / 4), so the vehicle neither sinks nor bounces.
  contact_points_frd_m:
    - [0.45, 0.45, 0.25]
    - [-0.45, -0.45, 0.25]
    - [0.45, -0.45, 0.25]
    - [-0.45, 0.45, 0.25]
  stiffness_n_per_m: 5394.0
  damping_n_s_per_m: 244.0
  friction_coefficient: 0.5
  tangential_damping_n_s_per_m: 200.0

powertrain:                         # vtolsim Anaconda motor: KV 145, R 0.042 ohm, i0 1.5 A
  motor_kv_rpm_per_v: 145.0
  motor_resistance_ohm: 0.042
  motor_no_load_current_a: 1.5
  esc_efficiency: 0.95              # choice: a typical FOC ESC at mid load
  # Optional (not the paper's model, so off): the pack voltage at which k_m was measured;
  # with it the rotors' top speed falls with the terminal voltage (a sagging or empty pack).
  # speed_reference_voltage_v: 50.4   # 12S full (k_m = 650 rad/s was derived there)

battery:
  # choice: 12S (vtolsim's 12S) 16 Ah LiPo, two 6S 16 Ah packs in series, as 10-15 kg VTOLs
  # carry; ~3 mohm per cell. Hover draws ~30 A (about 30 min), cruise ~5 A.
  cells: 12
  capacity_mah: 16000.0
  internal_resistance_ohm: 0.036
  initial_state_of_charge: 1.0
  base_load_a: 0.5
  low_threshold: 0.15
