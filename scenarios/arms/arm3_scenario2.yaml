# yaml-language-server: $schema=../../ppc_mj/schemas/scenario.schema.json
# Six spatial three-joint arms (models/arm3.xml: a turret yawing about the vertical, a shoulder and an elbow
# pitching; gravity, viscous joint damping, motor armature) on scenario 2's directed ring (agent 1 sees the
# leader), tracking a faster joint trajectory than the planar arms' (the turret sweeps +-0.8 rad, two sines per
# joint up to 3.1 rad/s) in a formation. PPC (reference backend) from estimates within 30 % of the truth,
# adapting. `ppc-mj validate` gives the rule's rate; the controller runs at 5 kHz, once per physics step.
name: arm3_scenario2
duration: 8.0
timestep: 2.0e-4
integrator: RK4
control_rate: 5000
log_rate: 100
seed: 1
agents:
  kind: chain
  model: models/arm3.xml
  count: 6
  initial_state: {random: {spread: 0.3}}
leader:
  type: multisine
  terms:
    - {amplitude: [0.8, 0.3, 0.4], frequency: [0.9, 1.3, 1.7], phase: [0.0, 1.0, 2.0]}
    - {amplitude: [0.1, 0.1, 0.15], frequency: [2.3, 2.9, 3.1], phase: [0.5, 0.0, 1.5]}
  offset: [0.0, 0.3, 0.7]
graph:
  neighbors: {1: [0, 6], 2: [1], 3: [2], 4: [3], 5: [4], 6: [5]}
  formation:  # c_i = 0.15 cos(2 pi (i - 1) / 6 + j) rad for joint j = 0, 1, 2
    1: [0.150, 0.081, -0.062]
    2: [0.075, -0.069, -0.149]
    3: [-0.075, -0.150, -0.087]
    4: [-0.150, -0.081, 0.062]
    5: [-0.075, 0.069, 0.149]
    6: [0.075, 0.150, 0.087]
controller:
  type: ppc
  backend: reference
  gains: {kp: 0.5, kv: 4.0, Gamma: 0.02, gamma: 1.0}
  performance: {decay: 1.0, rho_inf: 0.05, rho0: auto}
  initial_estimate: {relative_error: 0.3}
