# yaml-language-server: $schema=../../ppc_mj/schemas/scenario.schema.json
# chung2009 gains tuned on scenarios/scenario1_1khz.yaml by `ppc-mj tune scenarios/scenario1_1khz.yaml --controller chung2009 --samples 24 --seed 0`:
# random search, seed 0, 24 samples log-uniform over {'lam': (0.1, 10.0), 'k1': (0.5, 50.0), 'k2': (0.05, 20.0), 'Gamma': (0.001, 1.0)}.
# Objective: least integral of sum_i |u_i|^2 dt with every |e_ij| / rho_ij < 1 (the scenario's PPC envelope).
# Best: sample 16, max |e|/rho = 0.6779, effort = 0.9941
name: scenario1_1khz_chung2009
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
leader: {type: cone, aperture: 0.5235987755982988, frequency: 0.1, scale: 1.0}
graph:
  neighbors:
    1: [0, 2, 6]
    2: [1, 3]
    3: [2, 4]
    4: [0, 3, 5]
    5: [4, 6]
    6: [1, 5]
  offsets: {}
controller:
  type: chung2009
  backend: reference
  performance: {decay: 0.16, rho_inf: 0.2, rho0: auto}
  initial_estimate: {relative_error: 0.5}
  gains: {lam: 0.644, k1: 1.25, k2: 0.0861, Gamma: 0.0551}
