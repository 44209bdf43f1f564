# NDI baseline: M = J nu + omega x J omega - M_a_hat, nu from a PD on the Euler errors.
# Fair tuning (how): zeta = 1 (critically damped: no overshoot, the PD's best 2 % settling for a
# given bandwidth), then omega_n by bisection so that the undisturbed 3 deg step on the nominal
# attitude model (hitl_bridge.control.bench_attitude.step_response with t_step_s=0, RW hover,
# vehicle inertia, 1 kHz) settles in the 2 % band at the same time as the FxTDO-FxTISMC with
# the paper's Table 1 gains: 3.36 s (FxTISMC 3.362 s, NDI 3.363 s, both 0 % overshoot).
# Nothing else is detuned; the reference TD is the one all three controllers share.
kind: controller
type: ndi
gains:
  omega_n_rad_s: 1.735
  zeta: 1.0
  reference_td:        # same as fxtdo_fxtismc.yaml
    r: 20.0
    h0_s: 0.004
