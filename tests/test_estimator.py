"""State estimator (joint encoders + IMU only) against the simulator's ground truth."""

import numpy as np
import pytest
from wip_sim_bridge.experiments.closed_loop import ClosedLoop, LqrStationKeeping
from wip_wbc.config import WbcConfig
from wip_wbc.estimator import StateEstimator


@pytest.mark.parametrize("robot", ["krang", "krang_planar"])
def test_estimate_matches_ground_truth_while_moving(robot):
    loop = ClosedLoop(robot, WbcConfig())
    truth0 = loop.sim.full_state()
    # drive: station 0.3 m ahead and (3-D) 0.4 rad to the left, plus a push
    loop.balance = LqrStationKeeping(loop.model, truth0, x_ref=0.3, psi_ref=0.4)
    loop.sim.apply_external_force("base_link", np.array([30.0, 10.0, 0.0]), 0.2)
    worst = {"q": 0.0, "nu": 0.0, "x": 0.0, "psi": 0.0, "xy": 0.0}
    moved = 0.0
    for _ in range(750):
        loop.tick()
        r = loop.sim.read_sensors()
        est = loop.estimator.update(
            r.time_s,
            r.joint_names,
            r.joint_positions,
            r.joint_velocities,
            r.imu_orientation_wxyz,
            r.imu_angular_velocity,
        ).state
        truth = loop.sim.full_state()
        worst["q"] = max(worst["q"], float(np.abs(est.q - truth.q).max()))
        worst["nu"] = max(worst["nu"], float(np.abs(est.nu - truth.nu).max()))
        worst["x"] = max(worst["x"], abs(est.x - truth.x))
        worst["psi"] = max(worst["psi"], abs(est.psi - truth.psi))
        worst["xy"] = max(worst["xy"], float(np.hypot(est.x0 - truth.x0, est.y0 - truth.y0)))
        moved = max(moved, abs(truth.x - truth0.x))
    print(f"\n{robot} estimator worst errors over 1.5 s (moved {moved:.3f} m): {worst}")
    assert moved > 0.05, "the scenario must move the robot"
    assert worst["q"] < 1e-6 and worst["psi"] < 1e-6
    # rates: the gyro and encoders are exact in simulation; x from wheel odometry
    assert worst["nu"] < 1e-4
    assert worst["x"] < 1e-4
    # x0, y0 are integrated from the odometry at the control period
    assert worst["xy"] < 1e-3
    if robot == "krang":
        assert abs(loop.sim.full_state().psi - truth0.psi) > 0.05, "the scenario must turn"


def test_bad_sensor_data_rejected():
    est = StateEstimator(("wl", "wr"), ("j2",), 0.25, 0.7, planar=False)
    names, pos, vel = ("wl", "wr", "j2"), np.zeros(3), np.zeros(3)
    quat, gyro = np.array([1.0, 0, 0, 0]), np.zeros(3)
    out = est.update(0.0, names, pos, vel, quat, gyro).state
    assert out.q.shape == (2,) and out.nu.shape == (4,)
    with pytest.raises(ValueError):
        est.update(0.0, ("wl", "j2"), pos[:2], vel[:2], quat, gyro)  # missing joint
    with pytest.raises(ValueError):
        est.update(0.0, names, pos, vel * np.nan, quat, gyro)
    with pytest.raises(ValueError):
        est.update(0.0, names, pos, vel, 2 * quat, gyro)
