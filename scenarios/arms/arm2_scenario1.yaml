# yaml-language-server: $schema=../../ppc_mj/schemas/scenario.schema.json
# Six planar two-link arms (models/arm2.xml: a vertical plane, gravity, viscous joint damping) on scenario 1's
# undirected graph, tracking a leader's joint trajectory (two sines per joint) in a formation: each arm's place is
# the leader's joint angles less its offset c_i. PPC (reference backend: Pinocchio's regressor with gravity and the
# joints' friction in it) from estimates within 30 % of the truth, adapting. The rule's rate for this envelope is
# a few kHz (`ppc-mj validate`); the controller runs at 5 kHz, once per physics step.
name: arm2_scenario1
duration: 8.0
timestep: 2.0e-4
integrator: RK4
control_rate: 5000
log_rate: 100
seed: 1
agents:
  kind: chain
  model: models/arm2.xml
  count: 6
  initial_state: {random: {spread: 0.3}}
leader:
  type: multisine
  terms:
    - {amplitude: [0.35, 0.3], frequency: [0.6, 0.9], phase: [0.0, 1.0]}
    - {amplitude: [0.1, 0.15], frequency: [1.7, 1.3], phase: [0.5, 0.0]}
  offset: [0.2, 0.6]
graph:
  neighbors: {1: [0, 2, 6], 2: [1, 3], 3: [2, 4], 4: [0, 3, 5], 5: [4, 6], 6: [1, 5]}
  formation:  # c_i = 0.15 cos(2 pi (i - 1) / 6 + j) rad for joint j = 0, 1
    1: [0.150, 0.081]
    2: [0.075, -0.069]
    3: [-0.075, -0.150]
    4: [-0.150, -0.081]
    5: [-0.075, 0.069]
    6: [0.075, 0.150]
controller:
  type: ppc
  backend: reference
  gains: {kp: 0.5, kv: 4.0, Gamma: 0.02, gamma: 1.0}
  performance: {decay: 1.0, rho_inf: 0.05, rho0: auto}
  initial_estimate: {relative_error: 0.3}
