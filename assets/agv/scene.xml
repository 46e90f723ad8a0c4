<!-- One tirl_agv on a floor, for viewing and quick checks (python -m mujoco.viewer --mjcf assets/agv/scene.xml). -->
<mujoco model="tirl_agv scene">
  <include file="agv.xml"/>
  <!-- the settings the executor uses (ExecutorConfig.sim_dt); implicitfast needs the wheel armature -->
  <option timestep="0.005" integrator="implicitfast"/>
  <visual>
    <headlight diffuse="0.6 0.6 0.6" ambient="0.3 0.3 0.3" specular="0 0 0"/>
    <quality offsamples="0" shadowsize="1024"/>
  </visual>
  <asset>
    <texture name="grid" type="2d" builtin="checker" rgb1="0.82 0.82 0.82" rgb2="0.74 0.74 0.74" width="256"
             height="256"/>
    <material name="grid" texture="grid" texrepeat="1 1" texuniform="true"/>
  </asset>
  <worldbody>
    <light pos="0 0 3" dir="0 0 -1" directional="true"/>
    <geom name="floor" type="plane" size="2 2 0.05" material="grid" contype="0" conaffinity="1"/>
  </worldbody>
</mujoco>
