# An mtrmap robot file (mtrmap.robots.RobotFile). Sections: robot (mtrmap.robot.RobotSpec; its
# drive: ackermann, skid or differential), steering (mtrmap.robot.SteeringSpec, Ackermann only),
# sensors (mtrmap.robots.SensorSpec: the lidar and its mount; none: on top of the body), motion
# (mtrmap.robots.MotionSpec: the follower's speeds and turns; none: the stated default), source.
# Units are in the field names: _m metres, _kg kilograms, _nm newton metres, _deg degrees,
# _s seconds. Every field is required but wheels_per_side (2) and bogie (false); `mtrmap robot
# show` draws the robot.
robot:
  name: mrover
  length_m: 1.0913
  width_m: 0.99
  height_m: 0.5075
  chassis_width_m: 0.63
  chassis_height_m: 0.5075
  ground_clearance_m: 0.322
  wheelbase_m: 0.8313
  track_m: 0.91
  wheel_radius_m: 0.13
  wheel_width_m: 0.08
  mass_kg: 50.0
  rear_wheel_mass_kg: 3.0
  front_wheel_mass_kg: 3.0
  sensor_mass_kg: 0.0
  sensor_height_m: 0.5
  com_offset_x_m: 0.0362
  com_height_m: 0.3096
  tyre_friction: 0.8
  max_wheel_torque_nm: 7.6
  drive_stiffness_nm_per_rad: 114.0
  drive_damping_nm_s: 1.9
  drive: skid
  wheels_per_side: 3
  bogie: true
motion:
  speed_mps: 0.5
  reverse_speed_mps: 0.2
  yaw_rate_deg_s: 120.0
  turning_radius_m: 1.4221
source: 'imported from umrover/mrover-ros2 (GPL-3.0; the figures only, not the file),
  urdf/rover/rover.urdf at c7572ba by mtrmap robot import --exclude-link left_rocker_link
  --exclude-link right_rocker_link --exclude-link arm_a_link: the rocker-bogie''s
  links beside the wheels and the arm (at its zero joint angles it reaches 1 m ahead)
  are not chassis; their masses count. Six wheels on three axles; the middle axle
  is 0.027 m ahead of midway and simulated midway. Its bogies are simulated (each
  side''s front and middle wheels on a beam pivoted midway between them); its rockers
  are held rigid. Edited [est]: max_wheel_torque_nm 7.6 (a 30 deg climb at the URDF''s
  mass on six driven wheels, with the Hunter SE''s margin of 1.43), drive_stiffness_nm_per_rad
  and drive_damping_nm_s scaled from the Hunter SE''s by the same torque ratio. Hunter
  SE defaults kept: tyre_friction 0.8, motion: 0.5 m/s, 0.2 m/s backward, 120 deg/s
  and arcs of turning_radius_m, the Hunter SE''s smallest turn at the chassis centre
  (as this robot was planned and driven before robot files had a motion section).'
