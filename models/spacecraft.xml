<!-- One spacecraft: a free rigid body with three body-frame torque motors.
     The inertia here is a placeholder; ppc_mj.plant sets the scenario's true J and mass.
     Geoms are visual only (no contacts): the bus is a box, the solar panels lie along +/-y,
     the antenna points along +z, so the shape shows the body axes. -->
<mujoco model="spacecraft">
  <option gravity="0 0 0" integrator="RK4" timestep="0.001"/>
  <default>
    <geom contype="0" conaffinity="0" density="0"/>
    <motor ctrllimited="false"/>
  </default>
  <worldbody>
    <body name="spacecraft">
      <freejoint name="root"/>
      <inertial pos="0 0 0" mass="10" fullinertia="4.0 3.5 4.5 0.5 0.25 0.35"/>
      <geom name="bus" type="box" size="0.30 0.20 0.25" rgba="0.80 0.80 0.85 1"/>
      <geom name="panel_pos_y" type="box" pos="0 0.70 0" size="0.20 0.45 0.01" rgba="0.15 0.25 0.70 1"/>
      <geom name="panel_neg_y" type="box" pos="0 -0.70 0" size="0.20 0.45 0.01" rgba="0.15 0.25 0.70 1"/>
      <geom name="antenna" type="cylinder" pos="0 0 0.40" size="0.03 0.15" rgba="0.90 0.70 0.20 1"/>
      <geom name="nose_x" type="sphere" pos="0.36 0 0" size="0.05" rgba="0.85 0.15 0.15 1"/>
    </body>
  </worldbody>
  <actuator>
    <motor name="torque_x" joint="root" gear="0 0 0 1 0 0"/>
    <motor name="torque_y" joint="root" gear="0 0 0 0 1 0"/>
    <motor name="torque_z" joint="root" gear="0 0 0 0 0 1"/>
  </actuator>
</mujoco>
