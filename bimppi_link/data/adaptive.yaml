# The tuned vehicle with the adaptive controller of issue 14 (identify.py, control/adaptive.py):
#   bimppi sim adaptive     (fixed vs adaptive, nominal and perturbed vehicle, side by side)
# While the estimator does not trust its gravity estimate the law is the fallback below (the
# integral SDRE on the configured model, damped for the load it does not know yet); once it
# does, the estimated gravity is cancelled and the gains below (found by `bimppi sim tune`
# with gravity feed-forward: docs/tuning.md) are used.
extends: tuned

adaptive:
  online: true                 # the companion runs the estimator and this controller
  min_gravity_excitation: 1.0e-3  # gravity trusted once the data tell it from friction
  friction_compensation: true
  breakaway_friction: true     # measure k when the gear breaks free at a plan's start
  stiction_integrator: true    # hold the integrator while stuck ahead of the reference
  friction_arm_m: 0.008        # m: mu r_pipe of the SITL's pipe (mu 0.1, 16 cm): the prior
  viscous_nm_s_rad: 0.0        # N m s/rad
  forgetting: 0.9995           # per 5 ms sample: a memory of about 10 s
  motor_lag_s: 0.03            # s: the motors' lag, as the estimator models it
  keep_across_entries: true    # the learned load kept across entries (estimate reset)
  gravity_compensation: true
  q11: 4.434
  q22: 0.4064
  r: 1.0
  integral_gain: 1.249         # N m / (rad s)
  # The fallback law, flown until the gravity is trusted (and whenever trust is lost): the
  # tuned weights (q11 0.15, q22 0.50) ring with the gear's stick-slip and leave 151 of the
  # robustness box's 3888 loops unstable; with more rate weight every loop of the box is
  # stable (`bimppi sim robust --config adaptive --fallback`; docs/tuning.md, "The law
  # before the trust").
  fallback_q11: 0.5206
  fallback_q22: 1.0
  fallback_integral_gain: 18.51  # N m / (rad s): the tuned K_I
