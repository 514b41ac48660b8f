<!-- A planar two-link arm in the vertical x-z plane: hinges about y at the shoulder (the fixed base) and at the
     elbow (the end of the upper arm), gravity along -z, viscous joint damping, one torque motor per joint
     (gear 1: ctrl is the joint torque in N m). At x = 0 both links point along +x; a positive angle lowers
     them. The inertial elements are the arm's true parameters: the centres of mass sit a little off the links'
     axes and the inertias have products, so that no parameter vanishes by symmetry. Geoms are visual only.
     Pinocchio builds the controller's model from this same file (ppc_mj.agents.chain). -->
<mujoco model="arm2">
  <compiler angle="radian"/>
  <option gravity="0 0 -9.81" integrator="RK4" timestep="0.001"/>
  <default>
    <joint type="hinge" axis="0 1 0"/>
    <geom contype="0" conaffinity="0" density="0"/>
    <motor ctrllimited="false" gear="1"/>
  </default>
  <worldbody>
    <body name="arm">
      <geom name="base" type="cylinder" size="0.06 0.05" quat="0.7071068 0.7071068 0 0" rgba="0.30 0.30 0.35 1"/>
      <body name="upper">
        <joint name="shoulder" damping="0.5"/>
        <inertial pos="0.22 0.01 -0.015" mass="1.2" fullinertia="0.0035 0.028 0.029 0.0004 -0.0006 0.0002"/>
        <geom name="upper" type="capsule" fromto="0 0 0 0.5 0 0" size="0.035" rgba="0.85 0.45 0.15 1"/>
        <body name="fore" pos="0.5 0 0">
          <joint name="elbow" damping="0.3"/>
          <inertial pos="0.19 -0.005 0.012" mass="0.7" fullinertia="0.0015 0.012 0.0125 -0.0002 0.0003 0.0001"/>
          <geom name="fore" type="capsule" fromto="0 0 0 0.4 0 0" size="0.028" rgba="0.20 0.50 0.85 1"/>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="shoulder" joint="shoulder"/>
    <motor name="elbow" joint="elbow"/>
  </actuator>
</mujoco>
