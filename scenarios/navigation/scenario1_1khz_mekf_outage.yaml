# yaml-language-server: $schema=../../ppc_mj/schemas/scenario.schema.json
# Scenario 1 at 1 kHz with the attitude as flown, the star tracker blinded from 10 s to 14 s (6/6/40
# arcsec 1-sigma, 5 Hz, 50 ms latency) beside a STIM300-class MEMS gyro (500 ppm scale factor), fused per
# spacecraft by a 9-state MEKF (attitude, bias, scale factor); the controller acts on the estimate, the
# referee judges the truth. `ppc-mj validate` prints the noise floor (3e-4, the filter's covariance through
# Z(x) along the leader, 6.6e-4 in the outage) beside the control-rate rule; docs/navigation.md has the
# filter's consistency over 30 seeds, in the outage too.
name: scenario1_1khz_mekf_outage
duration: 60.0
timestep: 0.001
integrator: RK4
control_rate: 1000
log_rate: 100
seed: 1
spacecraft:
  count: 6
  inertia: {xx: 4.0, yy: 3.5, zz: 4.5, xy: 0.5, xz: 0.25, yz: 0.35}
  mass: 10.0
  initial_attitude: {random: {around: leader, max_angle_deg: 40}}
  initial_rate: {zeros: true}
  sensors:
    star_tracker: {noise_arcsec: [6.0, 6.0, 40.0], rate_hz: 5.0, latency: 0.05,
                   outages: [{start: 10.0, end: 14.0}]}
    gyro: {angle_random_walk: 0.15, rate_random_walk: 0.9, initial_bias: 5.0, scale_factor_ppm: 500.0}
leader: {type: cone, aperture: 0.5235987755982988, frequency: 0.1, scale: 1.0}
graph:
  neighbors: {1: [0, 2, 6], 2: [1, 3], 3: [2, 4], 4: [0, 3, 5], 5: [4, 6], 6: [1, 5]}
  offsets: {}
controller:
  type: ppc
  backend: fast
  gains: {kp: 1.0, kv: 4.0, Gamma: 0.06, gamma: 1.0}
  performance: {decay: 0.16, rho_inf: 0.2, rho0: auto}
  initial_estimate: {relative_error: 0.5}
navigation: {estimator: mekf}
