<!--
  trot12: a 12-DoF trot quadruped written for wlocomotion.

  Go1-class proportions: trunk 0.376 x 0.094 x 0.114 m (half-sizes below), hip-to-hip 0.376 m (x)
  and 0.094 m (y), thigh and calf 0.213 m, spherical feet of radius 0.02 m, total mass 12.74 kg.
  Joint order (this file's tree order, which is also Newton's and MuJoCo's qpos order):
    LF_HAA LF_HFE LF_KFE  RF_HAA RF_HFE RF_KFE  LH_HAA LH_HFE LH_KFE  RH_HAA RH_HFE RH_KFE
  HAA = hip abduction/adduction (about body x), HFE = hip flexion/extension (about y),
  KFE = knee flexion/extension (about y). A positive HFE angle swings the thigh backwards
  (foot behind the hip), a negative KFE angle folds the calf forwards.

  Actuators are position servos with the paper's joint PD gains Kp = 20 N m/rad, Kd = 0.5 N m s/rad
  (the paper, docs/design.md); force limits follow the Go1 motors (23.7 N m hip, 35.55 N m knee).
  Collision: trunk box, hip cylinders, thigh and calf capsules, foot spheres. Robot geoms do not
  collide with each other (contype 1 / conaffinity 0 on the robot); the world's terrain collides
  with all of them, so a trunk or thigh touching the ground is seen as a fall.
-->
<mujoco model="trot12">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="0.005" integrator="implicitfast" cone="pyramidal"/>

  <default>
    <joint armature="0.01" damping="0.0" frictionloss="0.0"/>
    <geom contype="1" conaffinity="0" condim="3" friction="1.0 0.005 0.0001" rgba="0.35 0.37 0.42 1"/>
    <position kp="20" kv="0.5"/>
    <default class="abduction">
      <joint axis="1 0 0" range="-0.863 0.863" actuatorfrcrange="-23.7 23.7"/>
      <position forcerange="-23.7 23.7" ctrlrange="-0.863 0.863"/>
    </default>
    <default class="hip">
      <joint axis="0 1 0" range="-0.686 4.501" actuatorfrcrange="-23.7 23.7"/>
      <position forcerange="-23.7 23.7" ctrlrange="-0.686 4.501"/>
    </default>
    <default class="knee">
      <joint axis="0 1 0" range="-2.818 -0.888" actuatorfrcrange="-35.55 35.55"/>
      <position forcerange="-35.55 35.55" ctrlrange="-2.818 -0.888"/>
    </default>
    <default class="foot">
      <geom type="sphere" size="0.02" pos="0 0 -0.213" condim="3" rgba="0.1 0.1 0.1 1"/>
    </default>
  </default>

  <worldbody>
    <body name="base" pos="0 0 0.30">
      <freejoint name="root"/>
      <inertial pos="0.0223 0.002 -0.0005" mass="5.204" diaginertia="0.0168 0.0631 0.0717"/>
      <geom name="trunk" type="box" size="0.1881 0.04675 0.057"/>
      <site name="imu" pos="0 0 0"/>

      <body name="LF_hip" pos="0.1881 0.04675 0">
        <inertial pos="-0.0054 0.0019 -0.0002" mass="0.680" diaginertia="0.000469 0.000807 0.000553"/>
        <joint name="LF_HAA" class="abduction"/>
        <geom name="LF_hip" type="cylinder" size="0.046 0.02" pos="0 0.045 0" zaxis="0 1 0"/>
        <body name="LF_thigh" pos="0 0.08 0">
          <inertial pos="-0.0037 -0.0222 -0.0327" mass="1.009" diaginertia="0.00539 0.00544 0.00069"/>
          <joint name="LF_HFE" class="hip"/>
          <geom name="LF_thigh" type="capsule" size="0.0245" fromto="0 0 0 0 0 -0.17"/>
          <body name="LF_calf" pos="0 0 -0.213">
            <inertial pos="0.0064 0 -0.1117" mass="0.196" diaginertia="0.00146 0.00147 0.0000245"/>
            <joint name="LF_KFE" class="knee"/>
            <geom name="LF_calf" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.17"/>
            <geom name="LF_foot" class="foot"/>
          </body>
        </body>
      </body>

      <body name="RF_hip" pos="0.1881 -0.04675 0">
        <inertial pos="-0.0054 -0.0019 -0.0002" mass="0.680" diaginertia="0.000469 0.000807 0.000553"/>
        <joint name="RF_HAA" class="abduction"/>
        <geom name="RF_hip" type="cylinder" size="0.046 0.02" pos="0 -0.045 0" zaxis="0 1 0"/>
        <body name="RF_thigh" pos="0 -0.08 0">
          <inertial pos="-0.0037 0.0222 -0.0327" mass="1.009" diaginertia="0.00539 0.00544 0.00069"/>
          <joint name="RF_HFE" class="hip"/>
          <geom name="RF_thigh" type="capsule" size="0.0245" fromto="0 0 0 0 0 -0.17"/>
          <body name="RF_calf" pos="0 0 -0.213">
            <inertial pos="0.0064 0 -0.1117" mass="0.196" diaginertia="0.00146 0.00147 0.0000245"/>
            <joint name="RF_KFE" class="knee"/>
            <geom name="RF_calf" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.17"/>
            <geom name="RF_foot" class="foot"/>
          </body>
        </body>
      </body>

      <body name="LH_hip" pos="-0.1881 0.04675 0">
        <inertial pos="0.0054 0.0019 -0.0002" mass="0.680" diaginertia="0.000469 0.000807 0.000553"/>
        <joint name="LH_HAA" class="abduction"/>
        <geom name="LH_hip" type="cylinder" size="0.046 0.02" pos="0 0.045 0" zaxis="0 1 0"/>
        <body name="LH_thigh" pos="0 0.08 0">
          <inertial pos="-0.0037 -0.0222 -0.0327" mass="1.009" diaginertia="0.00539 0.00544 0.00069"/>
          <joint name="LH_HFE" class="hip"/>
          <geom name="LH_thigh" type="capsule" size="0.0245" fromto="0 0 0 0 0 -0.17"/>
          <body name="LH_calf" pos="0 0 -0.213">
            <inertial pos="0.0064 0 -0.1117" mass="0.196" diaginertia="0.00146 0.00147 0.0000245"/>
            <joint name="LH_KFE" class="knee"/>
            <geom name="LH_calf" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.17"/>
            <geom name="LH_foot" class="foot"/>
          </body>
        </body>
      </body>

      <body name="RH_hip" pos="-0.1881 -0.04675 0">
        <inertial pos="0.0054 -0.0019 -0.0002" mass="0.680" diaginertia="0.000469 0.000807 0.000553"/>
        <joint name="RH_HAA" class="abduction"/>
        <geom name="RH_hip" type="cylinder" size="0.046 0.02" pos="0 -0.045 0" zaxis="0 1 0"/>
        <body name="RH_thigh" pos="0 -0.08 0">
          <inertial pos="-0.0037 0.0222 -0.0327" mass="1.009" diaginertia="0.00539 0.00544 0.00069"/>
          <joint name="RH_HFE" class="hip"/>
          <geom name="RH_thigh" type="capsule" size="0.0245" fromto="0 0 0 0 0 -0.17"/>
          <body name="RH_calf" pos="0 0 -0.213">
            <inertial pos="0.0064 0 -0.1117" mass="0.196" diaginertia="0.00146 0.00147 0.0000245"/>
            <joint name="RH_KFE" class="knee"/>
            <geom name="RH_calf" type="capsule" size="0.013" fromto="0 0 0 0 0 -0.17"/>
            <geom name="RH_foot" class="foot"/>
          </body>
        </body>
      </body>
    </body>
  </worldbody>

  <actuator>
    <position name="LF_HAA" joint="LF_HAA" class="abduction"/>
    <position name="LF_HFE" joint="LF_HFE" class="hip"/>
    <position name="LF_KFE" joint="LF_KFE" class="knee"/>
    <position name="RF_HAA" joint="RF_HAA" class="abduction"/>
    <position name="RF_HFE" joint="RF_HFE" class="hip"/>
    <position name="RF_KFE" joint="RF_KFE" class="knee"/>
    <position name="LH_HAA" joint="LH_HAA" class="abduction"/>
    <position name="LH_HFE" joint="LH_HFE" class="hip"/>
    <position name="LH_KFE" joint="LH_KFE" class="knee"/>
    <position name="RH_HAA" joint="RH_HAA" class="abduction"/>
    <position name="RH_HFE" joint="RH_HFE" class="hip"/>
    <position name="RH_KFE" joint="RH_KFE" class="knee"/>
  </actuator>
</mujoco>
