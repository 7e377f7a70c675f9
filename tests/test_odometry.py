"""Issue 41: a pose the robot estimates (mtrmap.sim.odometry), and the loop working in it."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

import mtrmap.robots
from mtrmap.errors import MtrmapError
from mtrmap.grid import ElevationMap
from mtrmap.navigation.loop import NavigateConfig, Navigator
from mtrmap.pretrained import pretrained_student
from mtrmap.robots import load_robot
from mtrmap.sensing.lidar import lidar_preset
from mtrmap.sim.drive import DriveConfig, Vehicle
from mtrmap.sim.odometry import GYRO_BIAS_PER_DRIFT, OdometryConfig

HUNTER = load_robot(Path(mtrmap.robots.__file__).with_name("hunter_se.yaml"))


def flat() -> ElevationMap:
    return ElevationMap.from_array(np.zeros((400, 400), np.float32), 0.04, (-8.0, -8.0))


def drive_straight(odometry: OdometryConfig, emap: ElevationMap | None = None, seconds=12.0):
    """(true, estimated) (x, y, yaw) after following a straight line east from (-5, 0)."""
    vehicle = Vehicle(emap or flat(), DriveConfig(), HUNTER.robot, HUNTER.steering, None, odometry)
    assert vehicle.start((-5.0, 0.0, 0.0)) == ""
    assert vehicle.estimated_pose() == pytest.approx(vehicle.pose())  # it starts at the truth
    path = np.c_[np.linspace(-5, 5, 200), np.zeros(200), np.zeros(200)]
    assert vehicle.follow(path, seconds) == ""
    return np.array(vehicle.pose()), np.array(vehicle.estimated_pose())


def test_calibrated_odometry_on_flat_ground_is_within_half_a_percent():
    true, est = drive_straight(OdometryConfig())
    driven = true[0] + 5.0
    assert driven > 5.0
    assert abs(est[0] + 5.0 - driven) < 0.005 * driven
    assert abs(est[1] - true[1]) < 0.02 and abs(est[2] - true[2]) < math.radians(0.5)


def test_a_wheel_scale_error_and_a_gyro_bias_drift_as_stated():
    true, est = drive_straight(OdometryConfig(scale_error=0.03))
    assert (est[0] + 5.0) / (true[0] + 5.0) == pytest.approx(1.03, abs=0.005)
    true, est = drive_straight(OdometryConfig(gyro_bias_deg_s=0.5), seconds=10.0)
    assert math.degrees(est[2] - true[2]) == pytest.approx(0.5 * 10.0, rel=0.1)


def test_drift_is_a_fraction_of_the_distance_and_refused_outside_its_range():
    cfg = OdometryConfig.for_drift(0.01)
    assert cfg.scale_error == 0.01
    assert math.radians(cfg.gyro_bias_deg_s) == pytest.approx(GYRO_BIAS_PER_DRIFT * 0.01)
    with pytest.raises(MtrmapError, match="fraction of the distance"):
        OdometryConfig.for_drift(0.7)
    with pytest.raises(MtrmapError, match="pose must be one of odometry, true"):
        NavigateConfig(pose="gps")


def test_a_localisation_fix_pulls_a_drifting_estimate_back():
    drifting = drive_straight(OdometryConfig(scale_error=0.2))
    fixed = drive_straight(OdometryConfig(scale_error=0.2, fix_every_s=1.0, fix_std_m=0.01))
    assert abs(drifting[1][0] - drifting[0][0]) > 0.8
    assert abs(fixed[1][0] - fixed[0][0]) < 0.25  # at most a second of 20 % since the last


def test_the_loop_maps_plans_and_follows_with_its_estimate():
    """Round a wall with odometry: the robot arrives and its estimate is off by centimetres
    to decimetres (slip when it reverses); with 20 % drift its map of the wall is misplaced
    and it never claims success where it is not: it ends 'lost' or short of the goal."""
    rows, cols = np.indices((200, 200))
    x, y = cols * 0.04 - 4 + 0.02, rows * 0.04 - 4 + 0.02  # cell centres, map frame
    wall = (np.abs(x) < 0.25) & (np.abs(y) < 1.5)
    emap = ElevationMap.from_array(np.where(wall, 0.6, 0.0).astype(np.float32), 0.04, (-4, -4))
    runs = {}
    for pose, drift in (("true", 0.0), ("odometry", 0.0), ("odometry", 0.2)):
        nav = Navigator(emap, pretrained_student(), lidar_preset("vlp16"),
                        NavigateConfig(pose=pose, drift=drift))  # fmt: skip
        runs[pose, drift] = nav.run((-3.0, 0.0, 0.0), (3.0, 0.0, None))
    truth, odo, bad = runs["true", 0.0], runs["odometry", 0.0], runs["odometry", 0.2]
    assert truth.success and truth.pose_error_m["max"] == 0.0
    assert odo.success and 0.0 < odo.pose_error_m["max"] < 0.3, odo.pose_error_m
    assert odo.pose == "odometry" and odo.map_error_m["median"] < 0.02
    assert bad.pose_error_m["final"] > 0.5
    if bad.success:  # reached by the truth: never by the estimate alone
        assert math.hypot(bad.final_x - 3.0, bad.final_y) <= 0.5
    else:
        assert bad.reason in ("lost", "no path", "time out", "stall"), bad.detail
