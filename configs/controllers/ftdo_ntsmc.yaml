# FTDO-NTSMC baseline: s = e1 + (1/beta) sig^(p/q)(e2), power-rate + exponential reaching law
# v = -k_s s - k_p sig^rho(s), Levant super-twisting disturbance observer.
# Fair tuning (how): p/q = 5/3 (Feng et al.'s usual choice; 7/5 gave the same settling with
# overshoot), rho = 0.5, k_s = k_p = k, beta = 1; then k by bisection so that the undisturbed
# 3 deg step on the nominal attitude model (hitl_bridge.control.bench_attitude.step_response
# with t_step_s=0, RW hover, vehicle inertia, 1 kHz) settles in the 2 % band, on its slowest
# axis, at the same time as the FxTDO-FxTISMC with Table 1 gains: FxTISMC 3.362 s, NTSMC 3.362 s
# (roll/yaw; pitch 2.35 s), both 0 % overshoot. The NTSMC's last percent is a slow creep
# (s-dot ~ |e2|^(p/q-1) -> 0), so its settling time is very sensitive to k: k = 1.237 settles
# pitch at 3.36 s but roll/yaw only at 4.6 s.
# Observer: Levant's lambda0 = 1.1, lambda1 = 1.5; L = 5 rad/s^3 is ~4x the paper's M_d rate
# bound (|M_d-dot| <= 0.4 pi N m/s over J_yy = 1.135 kg m^2 -> 1.1 rad/s^3). L sets the discrete
# chattering of d_hat (~lambda0 L dt per step), so it is not made larger than needed.
kind: controller
type: ftdo-ntsmc
gains:
  beta: 1.0
  p: 5
  q: 3
  k_s: 1.315
  k_p: 1.315
  rho: 0.5
  observer:
    lipschitz: 5.0
    lambda0: 1.1
    lambda1: 1.5
  reference_td:        # same as fxtdo_fxtismc.yaml
    r: 20.0
    h0_s: 0.004
  compensate_kinematics: true
