# yaml-language-server: $schema=../../ppc_mj/schemas/scenario.schema.json
# The case in which navigation, not the control rate, bounds the envelope: scenario 1 at 1 kHz with
# representative low-grade sensors, a coarse star tracker (100/100/600 arcsec 1-sigma, 1 Hz, 0.2 s latency)
# and a low-cost MEMS gyro (0.6 deg/sqrt(h), 20 deg/h/sqrt(h), 20 deg/h initial bias, 2000 ppm), fused by
# an MEKF; K_p lowered to 1e-5 so that the control-rate rule (rho_inf >= 5.1e-4) sits below the noise floor,
# both printed by `ppc-mj validate`. So weak a gain cannot follow the paper's cone leader (the tracking lag
# ends a run there at 9.2 s, rho = 0.014): the leader holds an attitude, the followers start within 0.2 deg
# of it and the envelope closes from 0.05 at 0.5 1/s, so rho_inf is reached within a short run and what the
# truth does near it is the estimator's error. The in-run floor is 2.6e-3 over 10-20 s (the initial bias is
# learnt slowly; the steady state is 1.9e-3), so `validate` warns that rho_inf = 2e-3 is below it from
# t = 9 s; of seeds 1-30, 21 held it, 29 held 3e-3 and all 30 held 4e-3 (docs/navigation.md has the sweep).
name: scenario1_1khz_lowgrade
duration: 20.0
timestep: 0.001
integrator: RK4
control_rate: 1000
log_rate: 100
seed: 1
spacecraft:
  count: 6
  inertia: {xx: 4.0, yy: 3.5, zz: 4.5, xy: 0.5, xz: 0.25, yz: 0.35}
  mass: 10.0
  initial_attitude: {random: {around: leader, max_angle_deg: 0.2}}
  initial_rate: {zeros: true}
  sensors:
    star_tracker: {noise_arcsec: [100.0, 100.0, 600.0], rate_hz: 1.0, latency: 0.2}
    gyro: {angle_random_walk: 0.6, rate_random_walk: 20.0, initial_bias: 20.0, scale_factor_ppm: 2000.0}
leader: {type: constant, value: [0.1, -0.05, 0.08]}
graph:
  neighbors: {1: [0, 2, 6], 2: [1, 3], 3: [2, 4], 4: [0, 3, 5], 5: [4, 6], 6: [1, 5]}
  offsets: {}
controller:
  type: ppc
  backend: fast
  gains: {kp: 1.0e-5, kv: 4.0, Gamma: 0.06, gamma: 1.0}
  performance: {decay: 0.5, rho_inf: 0.002, rho0: 0.05}
  initial_estimate: {relative_error: 0.5}
navigation: {estimator: mekf}
