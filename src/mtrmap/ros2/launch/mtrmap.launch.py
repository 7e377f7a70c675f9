"""mtrmap's loop on a robot with ROS 2 installed (docs/guide/ros2.md).

    ros2 launch "$(mtrmap ros2 launch-file)" [name:=value ...]

Starts mtrmap's nodes as processes (the ``mtrmap`` executable of the Python environment on
PATH, ``pip install 'mtrmap[ros2]'`` beside a sourced ROS 2, no ament package needed):

    /points + /odom -> mtrmap_elevation -> /elevation_map      (elevation:=mtrmap)
                       elevation_mapping -> /elevation_map      (elevation:=external)
    /elevation_map -> mtrmap_mapper -> /mtrmap
    /mtrmap + /odom + /goal_pose -> mtrmap_planner -> /plan, /mtrmap/status
    /plan + /odom -> mtrmap_follower -> /cmd_vel               (follower:=mtrmap)
    /plan -> Nav2's controller                                  (follower:=none)

Arguments (``ros2 launch ... --show-args`` lists them): every field of
``mtrmap.ros2.loop.LoopOptions`` but the simulator's: robot, any_robot, model, elevation,
follower, cycle_hz, speed_mps, goal_yaw and the topics points, odom, elevation_map, mtrmap,
plan, cmd_vel, goal; and ``executable`` (default ``mtrmap``). The nodes take the launch's
``--ros-args`` as any ROS node does.
"""

from dataclasses import fields

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, ExecuteProcess, OpaqueFunction
from launch.substitutions import LaunchConfiguration

from mtrmap.ros2.loop import SIM_ONLY, LoopOptions, node_commands

ARGUMENTS = [f for f in fields(LoopOptions) if f.name not in SIM_ONLY]


def _nodes(context):
    values = {f.name: LaunchConfiguration(f.name).perform(context) for f in ARGUMENTS}
    executable = LaunchConfiguration("executable").perform(context)
    return [
        ExecuteProcess(cmd=[executable, "ros2", *args], name=name, output="screen",
                       sigterm_timeout="2")  # fmt: skip
        for name, args in node_commands(LoopOptions.from_strings(values)).items()
    ]


def generate_launch_description() -> LaunchDescription:
    defaults = LoopOptions()
    declared = [
        DeclareLaunchArgument(
            f.name,
            default_value=_text(getattr(defaults, f.name)),
            description=f"LoopOptions.{f.name} (mtrmap.ros2.loop)",
        )
        for f in ARGUMENTS
    ]
    declared.append(DeclareLaunchArgument("executable", default_value="mtrmap",
                                          description="the mtrmap command"))  # fmt: skip
    return LaunchDescription([*declared, OpaqueFunction(function=_nodes)])


def _text(value) -> str:
    if value is None:
        return ""
    if isinstance(value, bool):
        return "true" if value else "false"
    return str(value)
