<!-- leg9: a benchmark robot that msk does not ship (benchmarks/bench_sim_mujoco.py, issue 18).
     A hanging leg: a ball-jointed hip and a hinged knee, gravity down -z.  Lengths [m], masses [kg]. -->
<mujoco model="leg9">
  <compiler angle="radian"/>
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body name="thigh" pos="0 0 0.5">
      <joint name="hip" type="ball" pos="0 0 0"/>
      <inertial pos="0 0 -0.15" mass="1.2" diaginertia="9.5e-3 9.5e-3 6.0e-4"/>
      <geom type="capsule" fromto="0 0 0 0 0 -0.3" size="0.02"/>
      <body name="shank" pos="0 0 -0.3">
        <joint name="knee" type="hinge" axis="0 1 0" limited="true" range="-2.0 0.05"/>
        <inertial pos="0 0 -0.12" mass="0.6" diaginertia="3.0e-3 3.0e-3 2.0e-4"/>
        <geom type="capsule" fromto="0 0 0 0 0 -0.25" size="0.015"/>
      </body>
    </body>
  </worldbody>
</mujoco>
