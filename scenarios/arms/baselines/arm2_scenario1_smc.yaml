# yaml-language-server: $schema=../../../ppc_mj/schemas/scenario.schema.json
# smc gains tuned on scenarios/arms/arm2_scenario1.yaml by `ppc-mj tune scenarios/arms/arm2_scenario1.yaml --controller smc --samples 12 --seed 0`:
# random search, seed 0, 12 samples log-uniform over {'lam': (0.1, 10.0), 'k': (0.5, 50.0), 'eta': (0.01, 5.0), 'phi': (0.005, 0.5)}.
# Objective: least integral of sum_i |u_i|^2 dt with every |e_ij| / rho_ij < 1 (the scenario's PPC envelope).
# Best: sample 2, max |e|/rho = 0.7091, effort = 2015
name: arm2_scenario1_smc
duration: 8.0
timestep: 0.0002
integrator: RK4
control_rate: 5000.0
log_rate: 100.0
seed: 1
agents:
  kind: chain
  model: models/arm2.xml
  count: 6
  initial_state:
    random: {spread: 0.3}
leader:
  type: multisine
  terms:
  - amplitude: [0.35, 0.3]
    frequency: [0.6, 0.9]
    phase: [0.0, 1.0]
  - amplitude: [0.1, 0.15]
    frequency: [1.7, 1.3]
    phase: [0.5, 0.0]
  offset: [0.2, 0.6]
graph:
  neighbors:
    1: [0, 2, 6]
    2: [1, 3]
    3: [2, 4]
    4: [0, 3, 5]
    5: [4, 6]
    6: [1, 5]
  formation:
    1: [0.15, 0.081]
    2: [0.075, -0.069]
    3: [-0.075, -0.15]
    4: [-0.15, -0.081]
    5: [-0.075, 0.069]
    6: [0.075, 0.15]
controller:
  type: smc
  performance: {decay: 1.0, rho_inf: 0.05, rho0: auto}
  initial_estimate: {relative_error: 0.3}
  gains: {lam: 4.23, k: 33.5, eta: 0.434, phi: 0.144}
