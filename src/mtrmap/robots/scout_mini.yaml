# An mtrmap robot file (mtrmap.robots.RobotFile). Sections: robot (mtrmap.robot.RobotSpec; its
# drive: ackermann, skid or differential), steering (mtrmap.robot.SteeringSpec), source.
# Units are in the field names: _m metres, _kg kilograms, _nm newton metres, _deg degrees,
# _s seconds. A field left out takes the Hunter SE's value; `mtrmap robot show` draws it.
robot:
  name: scout_mini
  length_m: 0.627
  width_m: 0.5752
  height_m: 0.251
  chassis_width_m: 0.395
  chassis_height_m: 0.251
  ground_clearance_m: 0.121
  wheelbase_m: 0.452
  track_m: 0.49
  wheel_radius_m: 0.0875
  wheel_width_m: 0.0852
  mass_kg: 22.0
  rear_wheel_mass_kg: 1.0
  front_wheel_mass_kg: 1.0
  sensor_mass_kg: 0.0
  sensor_height_m: 0.5
  com_offset_x_m: 0.0
  com_height_m: 0.1615
  tyre_friction: 0.8
  max_wheel_torque_nm: 3.4
  drive_stiffness_nm_per_rad: 51.0
  drive_damping_nm_s: 0.85
  drive: skid
steering:
  max_steer_deg: 22.0
  min_turning_radius_m: 1.36
  steer_rate_deg_s: 60.0
  steer_stiffness_nm_per_rad: 100.0
  steer_damping_nm_s: 4.0
  max_steer_torque_nm: 30.0
source: 'imported from westonrobot/scout_ros2 (BSD), scout_description/urdf/scout_mini/scout_mini.urdf
  at 34bf5df by mtrmap robot import. Edited [est]: max_wheel_torque_nm 3.4 (a 30 deg
  climb at the URDF''s mass, with the Hunter SE''s margin of 1.43), drive_stiffness_nm_per_rad
  and drive_damping_nm_s scaled from the Hunter SE''s by the same torque ratio. Hunter
  SE defaults kept: tyre_friction 0.8, steering (a skid robot plans its arcs with
  its turning radius).'
