# An mtrmap robot file (mtrmap.robots.RobotFile). Sections: robot (mtrmap.robot.RobotSpec; its
# drive: ackermann, skid or differential), steering (mtrmap.robot.SteeringSpec), source.
# Units are in the field names: _m metres, _kg kilograms, _nm newton metres, _deg degrees,
# _s seconds. A field left out takes the Hunter SE's value; `mtrmap robot show` draws it.
robot:
  name: hunter_se
  length_m: 0.82
  width_m: 0.69
  height_m: 0.68
  chassis_width_m: 0.64
  chassis_height_m: 0.31
  ground_clearance_m: 0.12
  wheelbase_m: 0.55
  track_m: 0.52
  wheel_radius_m: 0.1375
  wheel_width_m: 0.15
  mass_kg: 42.0
  rear_wheel_mass_kg: 4.5
  front_wheel_mass_kg: 2.5
  sensor_mass_kg: 4.0
  sensor_height_m: 0.5
  com_offset_x_m: -0.05
  com_height_m: 0.2
  tyre_friction: 0.8
  max_wheel_torque_nm: 20.0
  drive_stiffness_nm_per_rad: 300.0
  drive_damping_nm_s: 5.0
  drive: ackermann
steering:
  max_steer_deg: 22.0
  min_turning_radius_m: 1.36
  steer_rate_deg_s: 60.0
  steer_stiffness_nm_per_rad: 100.0
  steer_damping_nm_s: 4.0
  max_steer_torque_nm: 30.0
source: 'AgileX Hunter SE: its spec sheet, AgileX ROS driver and the MTrMap paper
  (mtrmap.robot names the source of each number)'
