# The paper's FxTDO-FxTISMC attitude controller (Chen et al. 2025, Table 1 gains).
kind: controller
type: fxtdo-fxtismc
gains:
  controller:          # eqs. 13-15, 45
    k1: 5.0
    k2: 5.0
    mu: 20.0
    sigma: 0.1
    upsilon: 0.95
  observer:            # eqs. 31-40
    l1: 0.001
    l2: 0.1
    k1: 10.0
    k2: 5.0
    upsilon: 0.95
  reference_td:        # Han TD on Theta_d; same r and h0 in all three controllers (fairness)
    r: 20.0            # rad/s^2: acceleration of the reference profile
    h0_s: 0.004        # >= the control step (250 Hz)
  y_td:                # Han TD on y = l2 zeta2; its x2 is y-dot (the disturbance estimate)
    r: 10000.0
    h0_s: 0.004
  compensate_kinematics: true   # cancel R2-dot omega and omega x J omega (paper: false)
