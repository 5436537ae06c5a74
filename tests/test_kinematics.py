"""The paper's Eq. 7–9 against hand-worked values, round trips and exact integration."""

import math

import pytest

from fusionnav.errors import UserError
from fusionnav.robot.kinematics import DiffDrive, Pose, wrap_angle

DRIVE = DiffDrive(wheel_radius_m=0.035, half_track_m=0.115)


def test_eq9_wheel_velocities_match_hand_worked_values():
    # phi_R = (0.1 + 0.5 * 0.115) / 0.035 = 4.5 rad/s; phi_L = (0.1 - 0.0575) / 0.035 = 1.2142857 rad/s
    right, left = DRIVE.wheel_velocities(0.1, 0.5)
    assert right == pytest.approx(4.5)
    assert left == pytest.approx(0.0425 / 0.035)


def test_eq9_straight_driving_turns_both_wheels_equally_and_spinning_turns_them_oppositely():
    assert DRIVE.wheel_velocities(0.1, 0.0) == pytest.approx((0.1 / 0.035, 0.1 / 0.035))
    right, left = DRIVE.wheel_velocities(0.0, 1.0)
    assert right == pytest.approx(0.115 / 0.035) and left == pytest.approx(-0.115 / 0.035)


def test_eq7_body_twist_matches_hand_worked_values():
    # x_dot = R/2 (4 + 2) = 0.105 m/s; theta_dot = R/(2L) (4 - 2) = 0.035 / 0.23 * 2 = 0.304348 rad/s
    linear, angular = DRIVE.body_twist(4.0, 2.0)
    assert linear == pytest.approx(0.105)
    assert angular == pytest.approx(0.07 / 0.23)


@pytest.mark.parametrize("linear, angular", [(0.1, 0.0), (0.1, 0.5), (0.1, -0.3), (0.0, 1.2), (-0.05, 0.2)])
def test_twist_to_wheels_to_twist_round_trips(linear, angular):
    assert DRIVE.body_twist(*DRIVE.wheel_velocities(linear, angular)) == pytest.approx((linear, angular))


def test_eq8_rotates_the_forward_velocity_into_the_global_frame():
    right, left = DRIVE.wheel_velocities(0.1, 0.5)
    x_dot, y_dot, theta_dot = DRIVE.global_velocity(math.pi / 2, right, left)
    assert (x_dot, y_dot, theta_dot) == pytest.approx((0.0, 0.1, 0.5), abs=1e-12)
    x_dot, y_dot, _ = DRIVE.global_velocity(math.radians(30), right, left)
    assert (x_dot, y_dot) == pytest.approx((0.1 * math.cos(math.radians(30)), 0.05))


def test_straight_drive_moves_along_the_heading():
    pose = Pose(1.0, 2.0, math.radians(30))
    for _ in range(10):
        pose = DRIVE.step_twist(pose, 0.1, 0.0, 0.2)
    assert pose.x_m == pytest.approx(1.0 + 0.2 * math.cos(math.radians(30)))
    assert pose.y_m == pytest.approx(2.0 + 0.2 * math.sin(math.radians(30)))
    assert pose.theta_rad == pytest.approx(math.radians(30))


def test_constant_turn_traces_the_circle_of_radius_v_over_omega_and_returns_to_the_start():
    v, omega, steps = 0.1, 0.5, 40
    dt = 2 * math.pi / omega / steps
    pose, start = Pose(0.0, 0.0, 0.0), Pose(0.0, 0.0, 0.0)
    centre = (0.0, v / omega)  # a left turn from heading 0 circles a centre on the left
    for _ in range(steps):
        pose = DRIVE.step_twist(pose, v, omega, dt)
        assert math.dist(pose[:2], centre) == pytest.approx(v / omega)
    assert pose.x_m == pytest.approx(start.x_m, abs=1e-9) and pose.y_m == pytest.approx(start.y_m, abs=1e-9)
    assert wrap_angle(pose.theta_rad - start.theta_rad) == pytest.approx(0.0, abs=1e-9)


def test_integration_does_not_depend_on_the_step_size():
    one = DRIVE.step_twist(Pose(0.0, 0.0, 0.3), 0.1, 0.4, 2.0)
    many = Pose(0.0, 0.0, 0.3)
    for _ in range(10):
        many = DRIVE.step_twist(many, 0.1, 0.4, 0.2)
    assert one == pytest.approx(many)


def test_quarter_turn_ends_where_geometry_says():
    # v = 0.1, omega = 0.5: radius 0.2 m; a quarter circle to the left from heading 0 ends at (0.2, 0.2)
    pose = DRIVE.step_twist(Pose(0.0, 0.0, 0.0), 0.1, 0.5, math.pi)
    assert pose == pytest.approx((0.2, 0.2, math.pi / 2))


def test_wrap_angle_keeps_headings_in_minus_pi_to_pi():
    assert wrap_angle(3 * math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-math.pi) == pytest.approx(math.pi)
    assert wrap_angle(-0.5 - 2 * math.pi) == pytest.approx(-0.5)


def test_impossible_wheel_geometry_is_refused():
    with pytest.raises(UserError, match="wheel radius"):
        DiffDrive(wheel_radius_m=0.0)
    with pytest.raises(UserError, match="half track"):
        DiffDrive(half_track_m=-1.0)
