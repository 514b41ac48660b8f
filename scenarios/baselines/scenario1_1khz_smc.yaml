# yaml-language-server: $schema=../../ppc_mj/schemas/scenario.schema.json
# smc gains tuned on scenarios/scenario1_1khz.yaml by `ppc-mj tune scenarios/scenario1_1khz.yaml --controller smc --samples 20 --seed 0`:
# random search, seed 0, 20 samples log-uniform over {'lam': (0.1, 10.0), 'k': (0.5, 50.0), 'eta': (0.01, 5.0), 'phi': (0.005, 0.5)}.
# Objective: least integral of sum_i |u_i|^2 dt with every |e_ij| / rho_ij < 1 (the scenario's PPC envelope).
# Best: sample 6, max |e|/rho = 0.6627, effort = 0.973
name: scenario1_1khz_smc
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
  type: smc
  backend: reference
  performance: {decay: 0.16, rho_inf: 0.2, rho0: auto}
  initial_estimate: {relative_error: 0.5}
  gains: {lam: 0.114, k: 0.886, eta: 0.646, phi: 0.0985}
