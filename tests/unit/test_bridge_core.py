"""The bridge's ROS-free core: frames, the command model, the safety rules, velocity
estimation, layouts and the fake robot's motion."""

from __future__ import annotations

import math
import random

import pytest
import torch

from spsp_bridge.frames import ArenaFrame, body_to_world, world_to_body, yaw_from_quaternion
from spsp_bridge.holonomic import HolonomicBody
from spsp_bridge.layout import LayoutError, load_layout, write_layout
from spsp_bridge.robot_channel import ESTOP, NO_COMMAND, NO_POSE, OK, RobotChannel
from spsp_bridge.safety import SafetyLimits, fence_velocity, limit_accel
from spsp_bridge.velocity_estimate import VelocityEstimator
from spsp_sim import constants as C
from spsp_sim.batched_env import BatchedSwarmEnv
from spsp_sim.tasks import FoodCollection

DT = C.DT


def channel(side_m: float = 2.0, **limits: float) -> RobotChannel:
    wide = {"max_speed_mps": 100.0, "max_accel_mps2": 1000.0, **limits}
    return RobotChannel(0, ArenaFrame(side_m), SafetyLimits(**wide), DT)


def test_arena_frame_round_trip_and_scale() -> None:
    frame = ArenaFrame(side_m=3.0, origin_x_m=1.0, origin_y_m=-2.0)
    assert frame.scale == 1.5
    assert frame.to_arena(1.0 + 1.5, -2.0 - 0.75) == pytest.approx((1.0, -0.5))
    assert frame.to_metres(*frame.to_arena(0.3, 0.4)) == pytest.approx((0.3, 0.4))
    assert frame.fence(0.5) == ((0.0, 2.0), (-3.0, -1.0))
    with pytest.raises(ValueError, match="positive"):
        ArenaFrame(side_m=float("nan"))


def test_body_frame_rotation() -> None:
    quarter = yaw_from_quaternion(0.0, 0.0, math.sin(math.pi / 4), math.cos(math.pi / 4))
    assert quarter == pytest.approx(math.pi / 2)
    # east in the world is to the right (-y) of a robot facing north
    assert world_to_body(1.0, 0.0, quarter) == pytest.approx((0.0, -1.0))
    assert body_to_world(*world_to_body(0.3, -0.7, 2.0), 2.0) == pytest.approx((0.3, -0.7))


def test_command_model_is_the_training_dynamics_scaled_to_metres() -> None:
    """A free sheep pushed +x by the simulator and by the bridge reaches the same speeds."""
    env = BatchedSwarmEnv(FoodCollection(1), num_envs=1, seed=0)
    env.state.pos[:] = 0.0  # centre of the arena: no wall contact for a few steps
    env.state.vel[:] = 0.0
    robot = channel(side_m=4.0)  # 2 m per arena unit
    sim_speeds, bridge_speeds = [], []
    for k in range(5):
        env.step(torch.zeros(1, 1, dtype=torch.long))  # action 0: +x
        sim_speeds.append(float(env.state.vel[0, 0, 0]))
        robot.on_pose(k * DT, k * DT, 0.0, 0.0, 0.0)
        robot.on_command(k * DT, k + 1, C.FOOD_SHEEP.accel * C.MASS, 0.0)
        bridge_speeds.append(robot.control(k * DT)[0] / 2.0)
    assert bridge_speeds == pytest.approx(sim_speeds, rel=1e-5)


def test_watchdog_stops_a_robot_without_commands_or_poses() -> None:
    robot = channel(command_timeout_s=0.5, pose_timeout_s=0.3)
    robot.on_pose(0.0, 0.0, 0.0, 0.0, 0.0)
    assert robot.control(0.0) == (0.0, 0.0) and robot.status == NO_COMMAND
    robot.on_command(0.0, 1, 5.0, 0.0)
    assert robot.control(0.1)[0] > 0 and robot.status == OK
    robot.on_pose(0.6, 0.6, 0.0, 0.0, 0.0)
    assert robot.control(0.6) == (0.0, 0.0) and robot.status == NO_COMMAND  # commands stopped
    robot.on_command(0.7, 2, 5.0, 0.0)
    assert robot.control(0.8)[0] > 0 and robot.status == OK
    robot.on_command(1.0, 3, 5.0, 0.0)
    assert robot.control(1.0) == (0.0, 0.0) and robot.status == NO_POSE  # poses stopped


def test_a_command_integrated_on_arrival_is_kept_not_integrated_again() -> None:
    """The bridge integrates a command of the latest tick as it arrives; the control tick then
    keeps that velocity (one integration per command, as one training step), through the
    watchdog and the geofence."""
    robot = channel(command_timeout_s=0.5, geofence_inset_m=0.1)  # fence at +-0.9 m
    robot.on_pose(0.0, 0.0, 0.0, 0.0, 0.0)
    robot.on_command(0.0, 1, 5.0, 0.0)
    arrived = robot.control(0.02)
    assert robot.control(0.1, integrate=False) == arrived  # kept
    assert robot.control(0.1)[0] > arrived[0]  # integrated again: faster
    robot.on_pose(0.2, 0.2, 0.9, 0.0, 0.0)  # at the east fence: the kept velocity is cut
    assert robot.control(0.2, integrate=False) == (0.0, 0.0) and robot.status == OK
    assert robot.control(0.8, integrate=False) == (0.0, 0.0) and robot.status != OK


def test_emergency_stop_zeroes_and_resets_the_integrator() -> None:
    robot = channel(max_accel_mps2=20.0)
    robot.on_pose(0.0, 0.0, 0.0, 0.0, 0.0)
    for k in range(5):
        robot.on_command(0.0, k + 1, 5.0, 0.0)
        moving = robot.control(0.0)
    assert moving[0] > 1.0
    assert robot.control(0.0, hold=ESTOP) == (0.0, 0.0) and robot.status == ESTOP
    # cleared: it starts again from rest, under the acceleration limit
    assert robot.control(0.0)[0] == pytest.approx(min(5.0 * DT, 20.0 * DT))


def test_geofence_cuts_only_the_outward_motion() -> None:
    fence = ((-1.0, 1.0), (-1.0, 1.0))
    assert fence_velocity(1.0, 0.0, 0.5, 0.3, fence, DT) == (0.0, 0.3)  # on the fence
    assert fence_velocity(1.2, 0.0, -0.5, 0.0, fence, DT) == (-0.5, 0.0)  # beyond: back in ok
    assert fence_velocity(0.98, 0.0, 1.0, 0.0, fence, DT) == pytest.approx((0.2, 0.0))
    assert fence_velocity(0.0, -1.0, 0.0, -2.0, fence, DT) == (0.0, 0.0)
    robot = channel(geofence_inset_m=0.1)  # fence at +-0.9 m
    robot.on_pose(0.0, 0.0, 0.9, 0.0, 0.0)
    robot.on_command(0.0, 1, 5.0, 5.0)
    vx, vy = robot.control(0.0)
    assert vx == 0.0 and vy > 0.0


@pytest.mark.parametrize(
    ("force", "why"),
    [
        ((float("nan"), 0.0), "non-finite"),
        ((0.0, float("inf")), "non-finite"),
        ((30.0, 0.0), "beyond the 10 N limit"),
    ],
)
def test_bad_commands_are_refused_and_change_nothing(force, why: str) -> None:
    robot = channel()
    robot.on_pose(0.0, 0.0, 0.0, 0.0, 0.0)
    assert robot.on_command(0.0, 1, 1.0, 0.0) is None
    problem = robot.on_command(0.0, 2, *force)
    assert problem is not None and why in problem
    assert robot.force == (1.0, 0.0) and robot.command_tick == 1
    assert "older" in robot.on_command(0.0, 0, 1.0, 1.0)


def test_speed_and_acceleration_limits() -> None:
    robot = channel(max_speed_mps=0.3, max_accel_mps2=2.0)
    robot.on_pose(0.0, 0.0, 0.0, 0.0, 0.0)
    speeds = []
    for k in range(10):
        robot.on_command(0.0, k + 1, 5.0, 5.0)
        speeds.append(math.hypot(*robot.control(0.0)))
    assert speeds[0] == pytest.approx(2.0 * DT)  # acceleration-limited
    assert max(speeds) == pytest.approx(0.3)  # speed-limited
    assert limit_accel(1.0, 0.0, 0.0, 0.0, 1.0, 0.5) == (0.5, 0.0)


def test_velocity_estimate_from_noisy_poses() -> None:
    rng = random.Random(0)
    est = VelocityEstimator(window_s=0.1, alpha=0.3)
    for k in range(200):  # 100 Hz, 0.4 m/s east, 0.2 m/s south, 2 mm noise
        t = k * 0.01
        assert est.update(t, 0.4 * t + rng.gauss(0, 0.002), -0.2 * t + rng.gauss(0, 0.002)) is None
    assert est.vx == pytest.approx(0.4, abs=0.03) and est.vy == pytest.approx(-0.2, abs=0.03)
    assert "not after" in est.update(1.0, 0.0, 0.0)
    assert est.update(3.0, float("nan"), 0.0) == "non-finite pose"


def test_layout_file(tmp_path) -> None:
    good = tmp_path / "arena.yaml"
    write_layout(good, [(0.1, -0.2), (0.3, 0.4)], [(0.0, 0.5)])
    entities = load_layout(good, metres_per_unit=1.5)
    assert [e.kind for e in entities] == [C.KIND_FOOD, C.KIND_FOOD, C.KIND_OBSTACLE]
    assert entities[2].radius_m == pytest.approx(C.OBSTACLE_RADIUS * 1.5)
    tracked = tmp_path / "tracked.yaml"
    tracked.write_text("food:\n  - {pose_topic: /vrpn_mocap/food_0/pose}\n")
    assert load_layout(tracked, 1.0)[0].position_m is None
    bad = {
        "missing": None,
        "food: [[1, 2]]": "exactly one of",
        "food:\n  - {position: [1]}": "position must be",
        "food:\n  - {position: [0, 0], radius: -1}": "radius must be",
        "robots: []": "expected a mapping",
        "food: [": "not valid YAML",
    }
    for text, why in bad.items():
        path = tmp_path / "bad.yaml"
        if text == "missing":
            path = tmp_path / "absent.yaml"
        else:
            path.write_text(text)
        with pytest.raises(LayoutError, match=why or "cannot read"):
            load_layout(path, 1.0)


def test_fake_robot_moves_in_its_body_frame_and_stops_on_its_own() -> None:
    robot = HolonomicBody(0.0, 0.0, yaw=math.pi / 2, max_accel=100.0)
    robot.command(0.0, 1.0, 0.0, 0.0, body_frame=True)  # forward, facing north
    for k in range(10):
        robot.step(k * 0.01, 0.01)
    assert robot.y == pytest.approx(0.1, abs=0.02) and abs(robot.x) < 1e-9
    robot.step(5.0, 0.01)  # commands stopped long ago
    assert (robot.vx, robot.vy) == (0.0, 0.0)
