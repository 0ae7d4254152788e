<!--
  ALMA on a flat floor, for outside tools without wbpose: MuJoCo's viewer (python -m
  mujoco.viewer, with this file as its mjcf argument) or any MuJoCo script.

  The robot, its solver and contact options and its "home" keyframe (standing at q_def, PD
  targets at q_def) come from alma.xml, included unchanged: they are the ones wbpose's training
  simulation uses with env.sim's defaults (SimCfg; tests/test_scene.py checks they agree). The
  floor is the ground wbpose.sim.model.add_ground builds: the same friction, condim and solver
  parameters and collision bits, with a checker texture for the eye.
  Left out: wbpose's contact sensors and the legs' torque-speed line (RobotCfg.saturation_effort,
  applied by wbpose.sim), so the legs here clamp at their plain force range.
-->
<mujoco model="alma scene">
  <include file="alma.xml"/>

  <statistic center="0 0 0.5" extent="1.6"/>

  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <rgba haze="0.15 0.25 0.35 1"/>
    <global azimuth="-130" elevation="-20"/>
  </visual>

  <asset>
    <texture type="2d" name="floor" builtin="checker" mark="edge" rgb1="0.35 0.4 0.45" rgb2="0.28 0.32 0.36"
             markrgb="0.6 0.6 0.6" width="300" height="300"/>
    <material name="floor" texture="floor" texuniform="true" texrepeat="5 5" reflectance="0.1"/>
  </asset>

  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <!-- contype 1, conaffinity 0: the robot's geoms list bit 1 in their conaffinity -->
    <geom name="floor" type="plane" size="50 50 0.1" contype="1" conaffinity="0"
          friction="1.0 0.005 0.0001" material="floor"/>
  </worldbody>
</mujoco>
