<!-- sphere5: the thesis' simulation model (Section 6.1.4, Fig. 6.2, Table B.3).
     A base and a movable link (1 kg, 0.2 m long, 0.02 m diameter) joined by a spherical joint.
     The link stands upright along +z above the joint (a joystick); gravity points down -z.
     Table B.3 gives the inertias about the centre of mass, which sits half-way up the link. -->
<mujoco model="sphere5">
  <compiler angle="radian"/>
  <option gravity="0 0 -9.81"/>
  <worldbody>
    <body name="link" pos="0 0 0">
      <joint name="ball" type="ball" pos="0 0 0"/>
      <inertial pos="0 0 0.1" mass="1.0" diaginertia="3.37e-3 3.37e-3 6.67e-5"/>
      <geom type="cylinder" fromto="0 0 0 0 0 0.2" size="0.01"/>
    </body>
  </worldbody>
</mujoco>
