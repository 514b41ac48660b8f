# yaml-language-server: $schema=../../../ppc_mj/schemas/scenario.schema.json
# smc gains tuned on scenarios/arms/arm3_scenario2.yaml by `ppc-mj tune scenarios/arms/arm3_scenario2.yaml --controller smc --samples 12 --seed 0`:
# random search, seed 0, 12 samples log-uniform over {'lam': (0.1, 10.0), 'k': (0.5, 50.0), 'eta': (0.01, 5.0), 'phi': (0.005, 0.5)}.
# Objective: least integral of sum_i |u_i|^2 dt with every |e_ij| / rho_ij < 1 (the scenario's PPC envelope).
# Best: sample 8, max |e|/rho = 0.9359, effort = 1604
name: arm3_scenario2_smc
duration: 8.0
timestep: 0.0002
integrator: RK4
control_rate: 5000.0
log_rate: 100.0
seed: 1
agents:
  kind: chain
  model: models/arm3.xml
  count: 6
  initial_state:
    random: {spread: 0.3}
leader:
  type: multisine
  terms:
  - amplitude: [0.8, 0.3, 0.4]
    frequency: [0.9, 1.3, 1.7]
    phase: [0.0, 1.0, 2.0]
  - amplitude: [0.1, 0.1, 0.15]
    frequency: [2.3, 2.9, 3.1]
    phase: [0.5, 0.0, 1.5]
  offset: [0.0, 0.3, 0.7]
graph:
  neighbors:
    1: [0, 6]
    2: [1]
    3: [2]
    4: [3]
    5: [4]
    6: [5]
  formation:
    1: [0.15, 0.081, -0.062]
    2: [0.075, -0.069, -0.149]
    3: [-0.075, -0.15, -0.087]
    4: [-0.15, -0.081, 0.062]
    5: [-0.075, 0.069, 0.149]
    6: [0.075, 0.15, 0.087]
controller:
  type: smc
  performance: {decay: 1.0, rho_inf: 0.05, rho0: auto}
  initial_estimate: {relative_error: 0.3}
  gains: {lam: 2.35, k: 10.0, eta: 0.721, phi: 0.03}
