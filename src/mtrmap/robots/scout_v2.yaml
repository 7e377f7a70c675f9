# An mtrmap robot file (mtrmap.robots.RobotFile). Sections: robot (mtrmap.robot.RobotSpec; its
# drive: ackermann, skid or differential), steering (mtrmap.robot.SteeringSpec, Ackermann only),
# sensors (mtrmap.robots.SensorSpec: the lidar and its mount; none: on top of the body), motion
# (mtrmap.robots.MotionSpec: the follower's speeds and turns; none: the stated default), source.
# Units are in the field names: _m metres, _kg kilograms, _nm newton metres, _deg degrees,
# _s seconds. Every field is required but wheels_per_side (2) and bogie (false); `mtrmap robot
# show` draws the robot.
robot:
  name: scout_v2
  length_m: 0.925
  width_m: 0.6996
  height_m: 0.3478
  chassis_width_m: 0.627
  chassis_height_m: 0.3478
  ground_clearance_m: 0.1378
  wheelbase_m: 0.498
  track_m: 0.5831
  wheel_radius_m: 0.1646
  wheel_width_m: 0.1165
  mass_kg: 52.0
  rear_wheel_mass_kg: 3.0
  front_wheel_mass_kg: 3.0
  sensor_mass_kg: 0.0
  sensor_height_m: 0.5
  com_offset_x_m: 0.0
  com_height_m: 0.2186
  tyre_friction: 0.8
  max_wheel_torque_nm: 15.0
  drive_stiffness_nm_per_rad: 225.0
  drive_damping_nm_s: 3.75
  drive: skid
  wheels_per_side: 2
  bogie: false
motion:
  speed_mps: 0.5
  reverse_speed_mps: 0.2
  yaw_rate_deg_s: 120.0
  turning_radius_m: 1.3826
source: 'imported from westonrobot/scout_ros2 (BSD), scout_description/urdf/scout_v2/scout_v2.urdf
  at 34bf5df by mtrmap robot import. The URDF''s four wheel joints are type fixed
  (its xacro makes them continuous); they were made continuous before the import.
  Edited [est]: max_wheel_torque_nm 15 (a 30 deg climb at the URDF''s mass, with the
  Hunter SE''s margin of 1.43), drive_stiffness_nm_per_rad and drive_damping_nm_s
  scaled from the Hunter SE''s by the same torque ratio. Hunter SE defaults kept:
  tyre_friction 0.8, motion: 0.5 m/s, 0.2 m/s backward, 120 deg/s and arcs of turning_radius_m,
  the Hunter SE''s smallest turn at the chassis centre (as this robot was planned
  and driven before robot files had a motion section).'
