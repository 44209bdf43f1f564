# NDI baseline: M = J nu + omega x J omega - M_a_hat, nu from a PD on the Euler errors.
# Fair tuning (how): zeta = 1 (critically damped), the reference TD shared by all three
# controllers, then the smallest omega_n on a grid (4, 4.5, 5, 6, 7, 8 rad/s) whose mean 2 %
# settling time over roll, pitch and yaw, on the full plant in the undisturbed RW-hover 3 deg
# step (configs/scenarios/step_rw_clean.yaml, ideal state), is no longer than FxTDO-FxTISMC's
# with the paper's Table 1 gains: FxTISMC 0.724/0.388/1.360 s (mean 0.824 s); NDI at 5 rad/s
# 0.664/0.584/1.048 s (mean 0.765 s); at 4.5 rad/s 0.872 s (slower).
# A first tuning on the controllers' own double-integrator model (equal settling from a step
# at reset, 3.36 s) gave 1.7 rad/s, an NDI too soft to fly the plant (the hover drift's
# aerodynamic moments flipped it): that would have been detuning, so the criterion was moved
# to the plant the experiments fly. NDI has no integral action, as the paper's baseline.
kind: controller
type: ndi
gains:
  omega_n_rad_s: 5.0
  zeta: 1.0
  reference_td:        # same as fxtdo_fxtismc.yaml
    r: 2.0
    h0_s: 0.02
