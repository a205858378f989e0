"""``rotate_orientation`` (the orientation update of every integrator) against the exact
rotation in float64 NumPy: one step over step angles across both of its paths (the series below
0.1 rad, the trigonometric form above), and the unit length over many steps."""

import numpy as np
import pytest
import warp as wp

from warpdem.kernels.orientation import rotate_orientation


@wp.kernel
def rotate_once(orientation_in: wp.array(dtype=wp.quat), angular_velocity_in: wp.array(dtype=wp.vec3), dt: float,
                orientation_out: wp.array(dtype=wp.quat)):
    i = wp.tid()
    orientation_out[i] = rotate_orientation(orientation_in[i], angular_velocity_in[i], dt)


@wp.kernel
def rotate_many(orientation_in: wp.array(dtype=wp.quat), angular_velocity_in: wp.array(dtype=wp.vec3), dt: float,
                steps: int, orientation_out: wp.array(dtype=wp.quat)):
    i = wp.tid()
    q = orientation_in[i]
    for _ in range(steps):
        q = rotate_orientation(q, angular_velocity_in[i], dt)
    orientation_out[i] = q


def hamilton(a, b):
    """Products of quaternions stored (x, y, z, w), float64, row by row."""
    av, aw = a[:, :3], a[:, 3:]
    bv, bw = b[:, :3], b[:, 3:]
    vector = aw * bv + bw * av + np.cross(av, bv)
    scalar = aw * bw - np.sum(av * bv, axis=1, keepdims=True)
    return np.hstack([vector, scalar])


def exact_rotation(q, omega, dt):
    """exp(omega dt / 2) q in float64."""
    rotation = omega * dt
    theta = np.linalg.norm(rotation, axis=1, keepdims=True)
    step = np.hstack([np.sin(theta / 2) * rotation / theta, np.cos(theta / 2)])
    return hamilton(step, q)


def random_unit_quaternions(rng, n):
    q = rng.normal(size=(n, 4))
    return q / np.linalg.norm(q, axis=1, keepdims=True)


def test_one_step_is_the_exact_rotation_on_both_paths():
    rng = np.random.default_rng(7)
    n = 4000
    q = random_unit_quaternions(rng, n)
    axis = random_unit_quaternions(rng, n)[:, :3]
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    theta = 10.0 ** rng.uniform(-6.0, np.log10(0.5), size=(n, 1))  # step angles 1e-6 .. 0.5 rad
    dt = 1e-4
    omega = axis * theta / dt
    q32, omega32 = q.astype(np.float32), omega.astype(np.float32)
    out = wp.zeros(n, dtype=wp.quat, device="cpu")
    wp.launch(rotate_once, n, inputs=[wp.array(q32, dtype=wp.quat), wp.array(omega32, dtype=wp.vec3), dt],
              outputs=[out], device="cpu")
    expected = exact_rotation(q32.astype(np.float64), omega32.astype(np.float64), np.float64(np.float32(dt)))
    error = np.abs(out.numpy().astype(np.float64) - expected).max(axis=1)
    # Components are at most 1; a step is a few dozen float32 operations, each rounding by at most
    # 6e-8, and the series' truncation is below 3e-11: 5e-7 is a few ulps of slack (measured
    # 1.7e-7). A wrong coefficient in the series (1/24 for 1/48 in S) misses by theta^3/48, 2e-5
    # near 0.1 rad; the cross product's operands swapped, by 0.08 (both checked).
    assert (theta < 0.1).sum() > 3000 and (theta >= 0.1).sum() > 300  # both paths taken
    assert error.max() < 5e-7, (error.max(), theta[np.argmax(error)])


def test_unit_length_holds_over_many_steps():
    rng = np.random.default_rng(11)
    n = 64
    q = random_unit_quaternions(rng, n).astype(np.float32)
    axis = rng.normal(size=(n, 3))
    axis /= np.linalg.norm(axis, axis=1, keepdims=True)
    dt = 1e-5
    omega = (axis * 100.0).astype(np.float32)  # 1e-3 rad per step, a resolved contact's scale
    steps = 100_000
    out = wp.zeros(n, dtype=wp.quat, device="cpu")
    wp.launch(rotate_many, n, inputs=[wp.array(q, dtype=wp.quat), wp.array(omega, dtype=wp.vec3), dt, steps],
              outputs=[out], device="cpu")
    norm = np.linalg.norm(out.numpy().astype(np.float64), axis=1)
    # The Newton renormalisation cancels each step's incoming deviation to first order, so |q|
    # stays within a few float32 ulps of 1 however many steps run (measured 8e-8). Without it
    # the rounding of each product accumulates: after 1e5 steps |q| was 2e-3 off (checked with
    # the renormalisation factor set to 1).
    assert np.abs(norm - 1.0).max() < 1e-6, np.abs(norm - 1.0).max()
    # The rotation itself: 10 rad about each axis. Each step adds an increment of about
    # theta/2 = 5e-4 to components of order 1, rounded to 6e-8, i.e. up to 1.2e-7 rad of the
    # step's angle; over 1e5 steps that may add up (bounded by 1e-2, a random walk would give
    # 4e-5; measured 6-7e-4 with this form and with the product after the series). 2e-3 keeps
    # that margin; a turn about the wrong axis or in the wrong sense is off by order 1. The
    # series' coefficients are the one-step test's.
    expected = q.astype(np.float64)
    rotation = omega.astype(np.float64) * np.float64(np.float32(dt)) * steps
    theta = np.linalg.norm(rotation, axis=1, keepdims=True)
    step = np.hstack([np.sin(theta / 2) * rotation / theta, np.cos(theta / 2)])
    expected = hamilton(step, expected)
    assert np.abs(out.numpy() - expected).max() == pytest.approx(0.0, abs=2e-3)
