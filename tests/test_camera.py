"""The pinhole camera of report §2-§3: eq. 2, moves along the camera axes (eq. 3), rays, field of view."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

import jaxrt
from jaxrt import camera as cam

#: float32 rotations and positions: a few ulps of 1 (rotations) or of the
#: coordinates (positions).
ATOL = 1e-6

angles = st.floats(-10.0, 10.0)
lengths = st.floats(-5.0, 5.0)
points = st.tuples(lengths, lengths, lengths)


def f64(x) -> np.ndarray:
    return np.asarray(x, np.float64)


def assert_rotation(r):
    r = f64(r)
    np.testing.assert_allclose(r.T @ r, np.eye(3), rtol=0, atol=ATOL)
    np.testing.assert_allclose(np.linalg.det(r), 1.0, rtol=0, atol=ATOL)  # no mirror


@settings(max_examples=50)
@given(angles)
def test_yaw_matrix_is_eq_2_and_orthonormal(theta):
    r = f64(cam.yaw_matrix(jnp.float32(theta)))
    assert_rotation(r)
    c, s = np.cos(np.float32(theta)), np.sin(np.float32(theta))
    np.testing.assert_allclose(r, [[c, 0, s], [0, 1, 0], [-s, 0, c]], rtol=0, atol=ATOL)


def test_host_yaw_matrix_has_the_bits_of_the_device_one():
    """A concrete angle's matrix is built on the host around one compiled cos/sin
    (start-up, issue 20); it must hold exactly the bits the traced (device) path
    gives, signed zeros included (a -0 direction component flips 1/d)."""
    import jax

    thetas = np.concatenate([[0.0, -0.0, np.pi, -np.pi / 2], np.linspace(-10, 10, 2001)]).astype(np.float32)
    device = jax.jit(jax.vmap(cam.yaw_matrix))(jnp.asarray(thetas))  # traced: the jnp path
    host = np.stack([np.asarray(cam.yaw_matrix(t)) for t in thetas])
    np.testing.assert_array_equal(host.view(np.uint32), np.asarray(device).view(np.uint32))


@settings(max_examples=50)
@given(angles, angles)
def test_turning_twice_stays_orthonormal_and_adds_angles(a, b):
    c = cam.rotate_yaw(cam.rotate_yaw(cam.make_camera(8, 8), a), b)
    assert_rotation(c.rotation)
    # Yaws about the same axis commute and add; float32 angles of up to 10
    # rad carry ~1e-6 of rounding each.
    np.testing.assert_allclose(f64(c.rotation), f64(cam.yaw_matrix(jnp.float32(a + b))), rtol=0, atol=4 * ATOL)


@settings(max_examples=50)
@given(angles, points, lengths, lengths, lengths)
def test_moves_go_along_the_camera_axes(theta, start, right, down, forward):
    """Eq. 3: the camera's right, down and forward axes are the columns of R."""
    c = cam.rotate_yaw(cam.make_camera(8, 8, position=start), theta)
    r = f64(c.rotation)
    moved = cam.move(c, right=right, down=down, forward=forward)
    step = f64(moved.position) - f64(c.position)
    np.testing.assert_allclose(step, right * r[:, 0] + down * r[:, 1] + forward * r[:, 2], rtol=0, atol=8 * ATOL)
    np.testing.assert_allclose(f64(moved.rotation), r, rtol=0, atol=0)  # a move does not turn
    # The named axes are those columns, and forward is where the camera looks.
    np.testing.assert_allclose(f64(c.right), r[:, 0])
    np.testing.assert_allclose(f64(c.forward), r[:, 2])
    _, centre = cam.primary_rays(c, jnp.float32(c.width / 2), jnp.float32(c.height / 2))
    np.testing.assert_allclose(f64(centre), r[:, 2], rtol=0, atol=ATOL)
    # Yaw leaves the down axis alone: the camera never rolls or pitches.
    np.testing.assert_allclose(r[:, 1], [0.0, 1.0, 0.0], rtol=0, atol=ATOL)


@settings(max_examples=50)
@given(angles, lengths)
def test_light_moves_along_the_camera_axes(theta, step):
    """The report's WASDQE light keys use the same axes as the camera."""
    c = cam.rotate_yaw(cam.make_camera(8, 8), theta)
    scene = jaxrt.get_preset("cornell", 8, 8).scene
    moved = cam.move_light(scene, c, right=step, forward=-step)
    delta = f64(moved.light.position) - f64(scene.light.position)
    r = f64(c.rotation)
    np.testing.assert_allclose(delta, step * (r[:, 0] - r[:, 2]), rtol=0, atol=8 * ATOL)


def test_centre_ray_of_the_default_camera_points_along_plus_z():
    # Odd size: the centre pixel's centre is the image centre.
    c = cam.make_camera(65, 65)
    o, d = cam.primary_rays(c, jnp.float32(32.5), jnp.float32(32.5))
    np.testing.assert_array_equal(f64(o), [0.0, 0.0, -3.0])
    np.testing.assert_allclose(f64(d), [0.0, 0.0, 1.0], rtol=0, atol=ATOL)
    # Even size: the four centre pixels point symmetrically about +z,
    # right and down for increasing column and row.
    c = cam.make_camera(64, 64)
    _, d = cam.primary_rays(c, jnp.float32([31.5, 32.5, 31.5, 32.5]), jnp.float32([31.5, 31.5, 32.5, 32.5]))
    d = f64(d)
    np.testing.assert_allclose(d.mean(0) / np.linalg.norm(d.mean(0)), [0.0, 0.0, 1.0], rtol=0, atol=ATOL)
    assert d[1, 0] > 0 > d[0, 0] and d[2, 1] > 0 > d[0, 1]


def test_field_of_view_with_f_equal_to_width_is_53_degrees():
    """``2 atan(W / 2f)`` with ``f = W`` is ``2 atan(0.5)`` = 53.13 degrees, not the
    report's printed 90 (its eq. 1 evaluates atan(1), which would need f = W/2)."""
    want = np.degrees(2 * np.arctan(0.5))
    np.testing.assert_allclose(want, 53.130102, atol=1e-6)
    for w, h in ((500, 500), (64, 48)):
        c = cam.make_camera(w, h)
        np.testing.assert_allclose(float(c.fov_degrees), want, rtol=1e-6)
        # The same angle between the rays through the left and right image edges.
        _, d = cam.primary_rays(c, jnp.float32([0.0, w]), jnp.float32([h / 2, h / 2]))
        d = f64(d)
        np.testing.assert_allclose(np.degrees(np.arccos(d[0] @ d[1])), want, rtol=1e-5)
    # 90 degrees needs f = W / 2.
    np.testing.assert_allclose(float(cam.make_camera(500, 500, focal=250).fov_degrees), 90.0, rtol=1e-6)


@settings(max_examples=50)
@given(points, points)
def test_look_at_points_the_forward_axis_at_the_target(position, target):
    p, t = np.asarray(position), np.asarray(target)
    to = t - p
    # Away from degenerate aims: the target not on top of the camera and not
    # straight up or down (where "up" cannot fix the roll).
    assume(np.linalg.norm(to) >= 1e-2 and np.linalg.norm(to[[0, 2]]) >= 1e-2 * np.linalg.norm(to))
    c = cam.look_at(cam.make_camera(8, 8, position=position), target)
    assert_rotation(c.rotation)
    np.testing.assert_allclose(f64(c.forward), to / np.linalg.norm(to), rtol=0, atol=ATOL)
    # No roll: the right axis is horizontal, and image rows go down (+y).
    assert abs(float(c.right[1])) <= ATOL
    assert float(c.down[1]) > 0
    np.testing.assert_array_equal(f64(c.position), f64(np.float32(position)))


def test_look_at_the_box_centre_from_the_default_camera_changes_nothing():
    """The lab camera already looks at the box centre, so its rotation stays the identity."""
    c = cam.make_camera(8, 8)
    np.testing.assert_allclose(f64(cam.look_at(c, (0.0, 0.0, 0.0)).rotation), f64(c.rotation), rtol=0, atol=ATOL)


@settings(max_examples=50)
@given(angles, angles, points)
def test_yaw_then_inverse_yaw_returns_the_camera(start, turn, position):
    c = cam.rotate_yaw(cam.make_camera(8, 8, position=position), start)
    back = cam.rotate_yaw(cam.rotate_yaw(c, turn), -turn)
    np.testing.assert_allclose(f64(back.rotation), f64(c.rotation), rtol=0, atol=4 * ATOL)
    np.testing.assert_array_equal(f64(back.position), f64(c.position))
    assert (back.width, back.height) == (c.width, c.height)
    np.testing.assert_array_equal(f64(back.focal), f64(c.focal))


# --------------------------------------------------------------------------
# Bad input names the argument and the fix (issue 21)
# --------------------------------------------------------------------------

@pytest.mark.parametrize(
    "kwargs, message",
    [
        (dict(yaw=float("nan")), "yaw: nan is not a finite number"),
        (dict(yaw=float("inf")), "yaw: inf is not a finite number"),
        (dict(yaw="0.3"), "yaw: expected a number, got '0.3'"),
        (dict(yaw=True), "yaw: expected a number, got True"),
        (dict(yaw=[0.1, 0.2]), r"yaw: expected a number, got \[0.1, 0.2\]"),
        (dict(focal="500"), "focal: expected a number, got '500'"),
        (dict(focal=float("nan")), "focal: nan is not a finite number"),
        (dict(focal=-1.0), "focal: -1.0 is not a positive focal length"),
        (dict(position=("0", "0", "-3")), "position: .* is not three finite numbers"),
        (dict(position=(0.0, 0.0, 1e39)), "position: .* is not three finite numbers"),
    ],
)
def test_make_camera_refuses_bad_numbers(kwargs, message):
    with pytest.raises(jaxrt.SceneError, match=message):
        cam.make_camera(8, 8, **kwargs)


@pytest.mark.parametrize("angle, message", [(float("nan"), "angle: nan is not a finite"), ("left", "angle: expected")])
def test_rotate_yaw_refuses_bad_angles(angle, message):
    with pytest.raises(jaxrt.SceneError, match=message):
        cam.rotate_yaw(cam.make_camera(8, 8), angle)


@pytest.mark.parametrize(
    "position, target, up, message",
    [
        ((0.0, 0.0, -3.0), (0.0, 0.0, -3.0), (0.0, -1.0, 0.0), r"target: \[0.0, 0.0, -3.0\] is the camera position"),
        ((1e4, 0.0, 0.0), (1e4 + 1e-4, 0.0, 0.0), (0.0, -1.0, 0.0), "target: .* is the camera position"),  # equal in float32
        ((0.0, 0.0, -3.0), (0.0, 5.0, -3.0), (0.0, -1.0, 0.0), "up: the target .* is straight along up"),
        ((0.0, 0.0, -3.0), (0.0, -5.0, -3.0), (0.0, -1.0, 0.0), "up: the target .* is straight along up"),
        ((0.0, 0.0, -3.0), (0.0, 0.0, 0.0), (0.0, 0.0, 0.0), r"up: \(0, 0, 0\) has no direction"),
        ((0.0, 0.0, -3.0), (0.0, np.nan, 0.0), (0.0, -1.0, 0.0), "target: .* is not three finite numbers"),
        ((0.0, 0.0, -3.0), "centre", (0.0, -1.0, 0.0), "target: 'centre' is not three finite numbers"),
    ],
)
def test_look_at_refuses_aims_without_a_direction_or_a_roll(position, target, up, message):
    c = cam.make_camera(8, 8, position=position)
    with pytest.raises(jaxrt.SceneError, match=message):
        cam.look_at(c, target, up)


def test_look_at_still_works_under_jit_and_grad():
    """Traced inputs are not checked (their values are unknown), so jit and grad still apply."""
    import jax

    c = cam.make_camera(8, 8)
    target = jnp.asarray([0.3, -0.2, 1.0], jnp.float32)
    jitted = jax.jit(cam.look_at)(c, target)
    np.testing.assert_allclose(f64(jitted.rotation), f64(cam.look_at(c, target).rotation), rtol=0, atol=ATOL)
    turned = jax.jit(cam.rotate_yaw)(c, jnp.float32(0.4))
    np.testing.assert_allclose(f64(turned.rotation), f64(cam.rotate_yaw(c, 0.4).rotation), rtol=0, atol=ATOL)
    g = jax.grad(lambda t: cam.look_at(c, t).forward[0])(target)
    assert np.isfinite(np.asarray(g)).all() and float(g[0]) > 0  # moving the target right turns forward right
    # A traced yaw inside make_camera (jit over the angle) is not refused either.
    rot = jax.jit(lambda y: cam.make_camera(8, 8, yaw=y).rotation)(jnp.float32(0.4))
    np.testing.assert_allclose(f64(rot), f64(cam.yaw_matrix(jnp.float32(0.4))), rtol=0, atol=ATOL)
