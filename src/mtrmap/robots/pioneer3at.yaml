# An mtrmap robot file (mtrmap.robots.RobotFile). Sections: robot (mtrmap.robot.RobotSpec; its
# drive: ackermann, skid or differential), steering (mtrmap.robot.SteeringSpec, Ackermann only),
# sensors (mtrmap.robots.SensorSpec: the lidar and its mount; none: on top of the body), motion
# (mtrmap.robots.MotionSpec: the follower's speeds and turns; none: the stated default), source.
# Units are in the field names: _m metres, _kg kilograms, _nm newton metres, _deg degrees,
# _s seconds. Every field is required but wheels_per_side (2) and bogie (false); `mtrmap robot
# show` draws the robot.
robot:
  name: pioneer3at
  length_m: 0.4972
  width_m: 0.469
  height_m: 0.2726
  chassis_width_m: 0.4652
  chassis_height_m: 0.2726
  ground_clearance_m: 0.0572
  wheelbase_m: 0.269
  track_m: 0.394
  wheel_radius_m: 0.111
  wheel_width_m: 0.075
  mass_kg: 27.4
  rear_wheel_mass_kg: 1.2
  front_wheel_mass_kg: 1.2
  sensor_mass_kg: 0.0
  sensor_height_m: 0.5
  com_offset_x_m: -0.0789
  com_height_m: 0.1636
  tyre_friction: 1.0
  max_wheel_torque_nm: 20.0
  drive_stiffness_nm_per_rad: 300.0
  drive_damping_nm_s: 5.0
  drive: skid
  wheels_per_side: 2
  bogie: false
motion:
  speed_mps: 0.5
  reverse_speed_mps: 0.2
  yaw_rate_deg_s: 120.0
  turning_radius_m: 1.3666
source: 'imported by mtrmap robot import from pioneer3at.urdf of romarcg/traversability_estimation
  (code/simulation/src/simulate_traversability/description, the Gazebo model of Chavez-Garcia
  et al.''s dataset; MobileRobots'' amr-ros-config model), meshes resolved from the
  same folder. Edited: tyre_friction 1.0 (Gazebo''s default mu, the URDF sets none).
  Hunter SE defaults kept: max_wheel_torque_nm 20 (far above what the 27 kg robot''s
  grip uses), the drive servo; motion: 0.5 m/s, 0.2 m/s backward, 120 deg/s and arcs
  of turning_radius_m, the Hunter SE''s smallest turn at the chassis centre (as this
  robot was planned and driven before robot files had a motion section).'
