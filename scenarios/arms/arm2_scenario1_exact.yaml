# yaml-language-server: $schema=../../ppc_mj/schemas/scenario.schema.json
# The deterministic variant of arm2_scenario1: every input is in this file. The controller's estimate is the
# true parameters (initial_estimate.relative_error: 0, the MJCF's inertial elements, armatures and dampings),
# adaptation is off (Gamma: 0) and the initial joint state is explicit, so no random draw enters the run: the
# closed loop is the chain's dynamics under (7a)-(7c) with the exact feedforward, which an independent
# implementation can reproduce from this file and models/arm2.xml.
name: arm2_scenario1_exact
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
  initial_state:
    x:
      - [0.105, 1.042]
      - [-0.041, 1.191]
      - [0.210, 0.956]
      - [0.595, 0.879]
      - [0.353, 0.500]
      - [0.325, 0.725]
    x_dot: [[0, 0], [0, 0], [0, 0], [0, 0], [0, 0], [0, 0]]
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
  gains: {kp: 0.5, kv: 4.0, Gamma: 0.0, gamma: 1.0}
  performance: {decay: 1.0, rho_inf: 0.05, rho0: auto}
  initial_estimate: {relative_error: 0.0}
