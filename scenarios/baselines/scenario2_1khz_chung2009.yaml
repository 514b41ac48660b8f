# yaml-language-server: $schema=../../ppc_mj/schemas/scenario.schema.json
# Scenario 2 (10x faster cone leader, directed ring) at 1 kHz run by chung2009 with the gains tuned on
# scenario 1, unchanged (from scenario1_1khz_chung2009.yaml): the paper's test of Section 4.1.
name: scenario2_1khz_chung2009
duration: 60.0
timestep: 0.001
integrator: RK4
control_rate: 1000.0
log_rate: 100.0
seed: 1
spacecraft:
  count: 6
  inertia: {xx: 4.0, yy: 3.5, zz: 4.5, xy: 0.5, xz: 0.25, yz: 0.35}
  mass: 10.0
  initial_attitude:
    random: {around: leader, max_angle_deg: 40}
  initial_rate: {zeros: true}
leader: {type: cone, aperture: 0.5235987755982988, frequency: 1.0, scale: 1.0}
graph:
  neighbors:
    1: [0, 6]
    2: [1]
    3: [2]
    4: [3]
    5: [4]
    6: [5]
  offsets: {}
controller:
  type: chung2009
  backend: reference
  gains: {lam: 0.644, k1: 1.25, k2: 0.0861, Gamma: 0.0551}
  performance: {decay: 0.16, rho_inf: 0.2, rho0: auto}
  initial_estimate: {relative_error: 0.5}
