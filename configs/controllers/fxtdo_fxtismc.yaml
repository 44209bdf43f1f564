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
    # r: acceleration of the reference profile, rad/s^2. A 3 deg step then takes 2 sqrt(step/r)
    # = 0.32 s, the time scale of the paper's Table 2 (0.42-0.46 s), and stays within the
    # hover's yaw authority (rotor drag only: ~3 N m, 1.7 rad/s^2); r = 20 asked 40 N m of yaw.
    r: 2.0
    # h0: 5 control steps; with h0 = dt the discrete fhan chattered on a reference that moves
    # every tick (the FW pitch reference of the altitude loop): ruddervators at 33 Hz, +-1.4 deg
    h0_s: 0.02
  y_td:                # Han TD on y = l2 zeta2; its x2 is y-dot (the disturbance estimate)
    r: 10000.0
    # h0 = 5 control steps: with h0 = dt the TD differentiates y almost raw, and the estimate
    # fed a ~25 Hz limit cycle through the rotor lag (lift throttles moving 1.8 /s in total
    # variation in a steady hover); 0.02 s cuts that to 0.015 /s at the same step RMSE (0.34 deg)
    h0_s: 0.02
  compensate_kinematics: true   # cancel R2-dot omega and omega x J omega (paper: false)
