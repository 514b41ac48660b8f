<!-- A spatial three-joint arm: a turret turning about the vertical z (yaw) on a fixed base, and a shoulder and
     an elbow pitching about the turret's y, gravity along -z, viscous joint damping and motor rotor inertia
     (armature), one torque motor per joint (gear 1: ctrl is the joint torque in N m). At x = 0 both links point
     along +x; a positive pitch lowers them. The inertial elements are the arm's true parameters: the centres
     of mass sit off the links' axes and the inertias have products, so that no parameter vanishes by
     symmetry. Geoms are visual only. Pinocchio builds the controller's model from this same file
     (ppc_mj.agents.chain). -->
<mujoco model="arm3">
  <compiler angle="radian"/>
  <option gravity="0 0 -9.81" integrator="RK4" timestep="0.001"/>
  <default>
    <joint type="hinge"/>
    <geom contype="0" conaffinity="0" density="0"/>
    <motor ctrllimited="false" gear="1"/>
  </default>
  <worldbody>
    <body name="arm">
      <geom name="base" type="cylinder" size="0.08 0.05" pos="0 0 0.05" rgba="0.30 0.30 0.35 1"/>
      <body name="turret" pos="0 0 0.1">
        <joint name="yaw" axis="0 0 1" damping="0.6" armature="0.02"/>
        <inertial pos="0.005 -0.004 0.06" mass="1.5" fullinertia="0.006 0.0065 0.004 0.0002 -0.0003 0.0001"/>
        <geom name="turret" type="cylinder" size="0.05 0.06" pos="0 0 0.06" rgba="0.55 0.55 0.60 1"/>
        <body name="upper" pos="0 0 0.12">
          <joint name="shoulder" axis="0 1 0" damping="0.5" armature="0.02"/>
          <inertial pos="0.2 0.01 -0.01" mass="1.2" fullinertia="0.0035 0.028 0.029 0.0004 -0.0006 0.0002"/>
          <geom name="upper" type="capsule" fromto="0 0 0 0.45 0 0" size="0.035" rgba="0.85 0.45 0.15 1"/>
          <body name="fore" pos="0.45 0 0">
            <joint name="elbow" axis="0 1 0" damping="0.3" armature="0.01"/>
            <inertial pos="0.18 -0.005 0.012" mass="0.7" fullinertia="0.0015 0.012 0.0125 -0.0002 0.0003 0.0001"/>
            <geom name="fore" type="capsule" fromto="0 0 0 0.4 0 0" size="0.028" rgba="0.20 0.50 0.85 1"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <motor name="yaw" joint="yaw"/>
    <motor name="shoulder" joint="shoulder"/>
    <motor name="elbow" joint="elbow"/>
  </actuator>
</mujoco>
