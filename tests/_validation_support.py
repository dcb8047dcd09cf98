"""The probe hand of the validation tests (contacts, penetration, self-collision, `retarget validate`)."""
from __future__ import annotations

R_TIP = 0.01
# base box at the origin; "tip" sphere 5 cm above it on a prismatic z joint; "tip2" sphere at x = 5 cm that
# slides along −x towards the tip (siblings: their pair is checked; each with the base is adjacent)
PROBE_URDF = f"""<robot name="probe">
  <link name="base"><collision><geometry><box size="0.02 0.02 0.02"/></geometry></collision></link>
  <link name="tip"><collision><geometry><sphere radius="{R_TIP}"/></geometry></collision></link>
  <link name="tip2"><collision><geometry><sphere radius="{R_TIP}"/></geometry></collision></link>
  <joint name="lift" type="prismatic"><parent link="base"/><child link="tip"/><origin xyz="0 0 0.05"/>
    <axis xyz="0 0 1"/><limit lower="-0.02" upper="0.04" effort="1" velocity="1"/></joint>
  <joint name="slide" type="prismatic"><parent link="base"/><child link="tip2"/><origin xyz="0.05 0 0.05"/>
    <axis xyz="-1 0 0"/><limit lower="0" upper="0.06" effort="1" velocity="1"/></joint>
</robot>"""
