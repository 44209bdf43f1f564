# FTDO-NTSMC baseline: s = e1 + (1/beta) sig^(p/q)(e2), power-rate + exponential reaching law
# v = -k_s s - k_p sig^rho(s), Levant super-twisting disturbance observer.
# Fair tuning (how): p/q = 5/3 (Feng et al.'s usual choice), rho = 0.5, beta = 1,
# k_s = k_p = k and the shared reference TD; then the smallest k on a grid (2.5, 3, 3.5, 4, 5,
# 6, 7) whose mean 2 % settling time over roll, pitch and yaw, on the full plant in the
# undisturbed RW-hover 3 deg step (configs/scenarios/step_rw_clean.yaml, ideal state), is no
# longer than FxTDO-FxTISMC's with Table 1 gains (mean 0.824 s): k = 3 gives 0.920/0.728/
# 0.696 s (mean 0.781 s), k = 2.5 gives 0.892 s (slower). (A first tuning on the
# double-integrator model from a step at reset gave k = 1.315, which settles roll in 4.2 s on
# the plant.)
# Observer: Levant's lambda0 = 1.1, lambda1 = 1.5; L = 5 rad/s^3 is ~4x the paper's M_d rate
# bound (|M_d-dot| <= 0.4 pi N m/s over J_yy = 1.135 kg m^2 -> 1.1 rad/s^3). L sets the discrete
# chattering of d_hat (~lambda0 L dt per step), so it is not made larger than needed.
kind: controller
type: ftdo-ntsmc
gains:
  beta: 1.0
  p: 5
  q: 3
  k_s: 3.0
  k_p: 3.0
  rho: 0.5
  observer:
    lipschitz: 5.0
    lambda0: 1.1
    lambda1: 1.5
  reference_td:        # same as fxtdo_fxtismc.yaml
    r: 2.0
    h0_s: 0.02
  compensate_kinematics: true
