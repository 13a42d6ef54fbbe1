<mujoco model="robomorph">
  <compiler angle="radian" autolimits="true" />
  <option timestep="0.005" gravity="0 0 -9.81" integrator="Euler" solver="Newton" iterations="1" ls_iterations="4" cone="pyramidal">
    <flag eulerdamp="disable" />
  </option>
  <custom>
    <numeric name="max_contact_points" data="60" />
    <numeric name="max_geom_pairs" data="45" />
  </custom>
  <visual>
    <global offwidth="1920" offheight="1080" azimuth="120" elevation="-20" />
    <quality shadowsize="2048" />
    <headlight ambient="0.3 0.3 0.3" diffuse="0.5 0.5 0.5" specular="0 0 0" />
  </visual>
  <asset>
    <texture name="skybox" type="skybox" builtin="gradient" rgb1="0.4 0.6 0.8" rgb2="0 0 0" width="256" height="256" />
    <texture name="checker" type="2d" builtin="checker" mark="edge" rgb1="0.2 0.3 0.4" rgb2="0.1 0.2 0.3" markrgb="0.8 0.8 0.8" width="300" height="300" />
    <texture name="ice_checker" type="2d" builtin="checker" mark="edge" rgb1="0.75 0.85 0.95" rgb2="0.65 0.78 0.9" markrgb="1 1 1" width="300" height="300" />
    <material name="floor" texture="checker" texrepeat="1 1" texuniform="true" reflectance="0.2" />
    <material name="ice" texture="ice_checker" texrepeat="1 1" texuniform="true" reflectance="0.4" />
    <material name="obstacle" rgba="0.55 0.45 0.35 1" />
    <material name="wall" rgba="0.6 0.6 0.65 0.5" />
    <material name="body" rgba="0.45 0.5 0.55 1" />
    <material name="limb" rgba="0.9 0.55 0.3 1" />
    <material name="wheel" rgba="0.15 0.15 0.15 1" />
    <material name="collider" rgba="0.9 0.2 0.2 0.3" />
  </asset>
  <worldbody>
    <light name="sun" directional="true" pos="0 0 5" dir="-0.3 0.3 -1" diffuse="0.7 0.7 0.7" specular="0.1 0.1 0.1" castshadow="true" />
    <geom name="terrain_floor" type="plane" pos="0 0 0" size="40 10 0.05" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="floor" />
    <geom name="terrain_ridge0" type="capsule" fromto="0.676405235 -10 -0.08 0.676405235 10 -0.08" size="0.1" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="obstacle" />
    <geom name="terrain_ridge1" type="capsule" fromto="1.540015721 -10 -0.06 1.540015721 10 -0.06" size="0.1" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="obstacle" />
    <geom name="terrain_ridge2" type="capsule" fromto="2.597873798 -10 -0.04 2.597873798 10 -0.04" size="0.1" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="obstacle" />
    <geom name="terrain_ridge3" type="capsule" fromto="3.72408932 -10 -0.02 3.72408932 10 -0.02" size="0.1" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="obstacle" />
    <geom name="terrain_ridge4" type="capsule" fromto="4.686755799 -10 0 4.686755799 10 0" size="0.1" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="obstacle" />
    <geom name="terrain_ridge5" type="capsule" fromto="5.402272212 -10 0.02 5.402272212 10 0.02" size="0.1" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="obstacle" />
    <geom name="terrain_ridge6" type="capsule" fromto="6.595008842 -10 0.04 6.595008842 10 0.04" size="0.1" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="obstacle" />
    <geom name="terrain_ridge7" type="capsule" fromto="7.484864279 -10 0.06 7.484864279 10 0.06" size="0.1" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="obstacle" />
    <geom name="terrain_ridge8" type="capsule" fromto="8.489678115 -10 0.08 8.489678115 10 0.08" size="0.1" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="obstacle" />
    <geom name="terrain_ridge9" type="capsule" fromto="9.54105985 -10 0.1 9.54105985 10 0.1" size="0.1" contype="0" conaffinity="1" condim="3" priority="1" friction="1 0.005 0.0001" material="obstacle" />
    <body name="link0" pos="-0.045 0 0.101" quat="0 0 0.707106781 0.707106781">
      <freejoint name="root" />
      <geom name="geom0" type="capsule" fromto="0 0 0 0.15 0 0" size="0.045" material="body" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.15" />
      <site name="head" pos="0.075 0 0" size="0.01" group="3" />
      <camera name="track" mode="trackcom" pos="-0.3 0.55 -1.5" xyaxes="-0.928476691 0 0.371390676 0.109803955 0.955294411 0.274509888" />
      <body name="link1" pos="0.15 0 0" quat="1 0 0 0">
        <geom name="geom1" type="capsule" fromto="0 0 0 0.15 0 0" size="0.045" material="body" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.15" />
        <body name="link4" pos="0.15 0 0" quat="1 0 0 0">
          <geom name="geom4" type="capsule" fromto="0 0 0 0.15 0 0" size="0.045" material="body" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.15" />
          <body name="link7" pos="0.075 0 0" quat="0.707106781 0 -0.707106781 0">
            <geom name="geom7" type="capsule" fromto="0 0 0 0.1 0 0" size="0.025" material="limb" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.1" />
            <body name="link11" pos="0.1 0 0" quat="1 0 0 0">
              <joint name="joint11" type="hinge" pos="0 0 0" axis="0 1 0" damping="0.05" armature="0.005" />
              <geom name="geom11" type="capsule" fromto="0 0 0 0.1 0 0" size="0.025" material="limb" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.1" />
              <body name="link13" pos="0.1 0 0" quat="1 0 0 0">
                <joint name="joint13" type="hinge" pos="0 0 0" axis="1 0 0" damping="0" armature="0.005" />
                <geom name="geom13" type="sphere" pos="0.05 0 0" size="0.1" group="3" material="collider" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0" />
                <geom name="visual13" type="cylinder" fromto="0 0 0 0.05 0 0" size="0.1" contype="0" conaffinity="0" group="1" mass="0.05" material="wheel" />
              </body>
            </body>
          </body>
          <body name="link8" pos="0.075 0 0" quat="0.707106781 0 0.707106781 0">
            <geom name="geom8" type="capsule" fromto="0 0 0 0.1 0 0" size="0.025" material="limb" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.1" />
            <body name="link12" pos="0.1 0 0" quat="1 0 0 0">
              <joint name="joint12" type="hinge" pos="0 0 0" axis="0 1 0" damping="0.05" armature="0.005" />
              <geom name="geom12" type="capsule" fromto="0 0 0 0.1 0 0" size="0.025" material="limb" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.1" />
              <body name="link14" pos="0.1 0 0" quat="1 0 0 0">
                <joint name="joint14" type="hinge" pos="0 0 0" axis="1 0 0" damping="0" armature="0.005" />
                <geom name="geom14" type="sphere" pos="0.05 0 0" size="0.1" group="3" material="collider" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0" />
                <geom name="visual14" type="cylinder" fromto="0 0 0 0.05 0 0" size="0.1" contype="0" conaffinity="0" group="1" mass="0.05" material="wheel" />
              </body>
            </body>
          </body>
        </body>
      </body>
      <body name="link2" pos="0.075 0 0" quat="0.707106781 0 -0.707106781 0">
        <geom name="geom2" type="capsule" fromto="0 0 0 0.1 0 0" size="0.025" material="limb" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.1" />
        <body name="link5" pos="0.1 0 0" quat="1 0 0 0">
          <joint name="joint5" type="hinge" pos="0 0 0" axis="0 1 0" damping="0.05" armature="0.005" />
          <geom name="geom5" type="capsule" fromto="0 0 0 0.1 0 0" size="0.025" material="limb" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.1" />
          <body name="link9" pos="0.1 0 0" quat="1 0 0 0">
            <joint name="joint9" type="hinge" pos="0 0 0" axis="1 0 0" damping="0" armature="0.005" />
            <geom name="geom9" type="sphere" pos="0.05 0 0" size="0.1" group="3" material="collider" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0" />
            <geom name="visual9" type="cylinder" fromto="0 0 0 0.05 0 0" size="0.1" contype="0" conaffinity="0" group="1" mass="0.05" material="wheel" />
          </body>
        </body>
      </body>
      <body name="link3" pos="0.075 0 0" quat="0.707106781 0 0.707106781 0">
        <geom name="geom3" type="capsule" fromto="0 0 0 0.1 0 0" size="0.025" material="limb" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.1" />
        <body name="link6" pos="0.1 0 0" quat="1 0 0 0">
          <joint name="joint6" type="hinge" pos="0 0 0" axis="0 1 0" damping="0.05" armature="0.005" />
          <geom name="geom6" type="capsule" fromto="0 0 0 0.1 0 0" size="0.025" material="limb" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0.1" />
          <body name="link10" pos="0.1 0 0" quat="1 0 0 0">
            <joint name="joint10" type="hinge" pos="0 0 0" axis="1 0 0" damping="0" armature="0.005" />
            <geom name="geom10" type="sphere" pos="0.05 0 0" size="0.1" group="3" material="collider" contype="1" conaffinity="0" condim="3" friction="0.9 0.005 0.0001" mass="0" />
            <geom name="visual10" type="cylinder" fromto="0 0 0 0.05 0 0" size="0.1" contype="0" conaffinity="0" group="1" mass="0.05" material="wheel" />
          </body>
        </body>
      </body>
    </body>
  </worldbody>
  <actuator>
    <general name="act5" joint="joint5" ctrllimited="true" ctrlrange="-1 1" forcelimited="true" forcerange="-1 1" gaintype="fixed" gainprm="5" biastype="affine" biasprm="0 -5 -0.2" />
    <general name="act6" joint="joint6" ctrllimited="true" ctrlrange="-1 1" forcelimited="true" forcerange="-1 1" gaintype="fixed" gainprm="5" biastype="affine" biasprm="0 -5 -0.2" />
    <general name="act9" joint="joint9" ctrllimited="true" ctrlrange="-1 1" forcelimited="true" forcerange="-1 1" gaintype="fixed" gainprm="0.5" biastype="affine" biasprm="0 0 -0.1" />
    <general name="act10" joint="joint10" ctrllimited="true" ctrlrange="-1 1" forcelimited="true" forcerange="-1 1" gaintype="fixed" gainprm="0.5" biastype="affine" biasprm="0 0 -0.1" />
    <general name="act11" joint="joint11" ctrllimited="true" ctrlrange="-1 1" forcelimited="true" forcerange="-1 1" gaintype="fixed" gainprm="5" biastype="affine" biasprm="0 -5 -0.2" />
    <general name="act12" joint="joint12" ctrllimited="true" ctrlrange="-1 1" forcelimited="true" forcerange="-1 1" gaintype="fixed" gainprm="5" biastype="affine" biasprm="0 -5 -0.2" />
    <general name="act13" joint="joint13" ctrllimited="true" ctrlrange="-1 1" forcelimited="true" forcerange="-1 1" gaintype="fixed" gainprm="0.5" biastype="affine" biasprm="0 0 -0.1" />
    <general name="act14" joint="joint14" ctrllimited="true" ctrlrange="-1 1" forcelimited="true" forcerange="-1 1" gaintype="fixed" gainprm="0.5" biastype="affine" biasprm="0 0 -0.1" />
  </actuator>
</mujoco>
