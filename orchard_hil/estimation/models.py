"""The EKF's state layout, motion model and measurement models, with their Jacobians. Pure functions.

State (column vector, 6 x 1), written once here:

    index  name   unit    meaning
    X      x      m       reference point, east of the datum
    Y      y      m       reference point, north of the datum
    THETA  theta  rad     heading, counter-clockwise from east, in (-pi, pi]
    V      v      m/s     forward speed
    W      w      rad/s   yaw rate
    BIAS   b      rad/s   gyro bias (the gyro reads w + b)

Motion: the unicycle of docs/CONTROL_LAW.md Eq. (6), x' = v cos(theta), y' = v sin(theta), theta' = w,
with v, w and b random walks (constant-velocity model). Discretised over a step dt with the
midpoint heading phi = theta + w dt / 2 (exact for straight lines, second order on arcs):

    x+     = x + v dt cos(phi)         y+ = y + v dt sin(phi)        theta+ = wrap(theta + w dt)

Its Jacobian F = d f / d state is the identity plus

    dx+/dtheta = -v dt sin(phi)        dx+/dv = dt cos(phi)          dx+/dw = -v dt^2 sin(phi) / 2
    dy+/dtheta =  v dt cos(phi)        dy+/dv = dt sin(phi)          dy+/dw =  v dt^2 cos(phi) / 2
    dtheta+/dw = dt

Measurements h(state), all Jacobians H = d h / d state:

    odometry     (v, w) from the wheels via Eq. (1)     H rows V, W (linear)
    gyro         w + b                                  H = e_W + e_BIAS (linear)
    chassis      (v, w, w + b): odometry and gyro of one telemetry cycle stacked, H rows of both
    gnss         antenna at (x, y) + Rot(theta) l       l = (forward, left) lever arm
                 dh/dtheta = (-sin l_f - cos l_l,  cos l_f - sin l_l)
    heading      theta (HDT, after the baseline offset) H = e_THETA
    course       theta, or theta + pi when reversing    H = e_THETA
"""

from __future__ import annotations

import math

import numpy as np

from orchard_hil.control.angles import wrap as wrap_angle
from orchard_hil.estimation.config import ProcessNoiseConfig
from orchard_hil.estimation.geodesy import lever_arm_offset

X, Y, THETA, V, W, BIAS = range(6)
DIM = 6
NAMES = ("x", "y", "theta", "v", "w", "gyro_bias")
UNITS = ("m", "m", "rad", "m/s", "rad/s", "rad/s")


def _constant(rows: list[list[float]]) -> np.ndarray:
    a = np.array(rows, dtype=float)
    a.flags.writeable = False
    return a


_IDENTITY = _constant(np.eye(DIM).tolist())


ODOMETRY_H = _constant([[0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0]])
GYRO_H = _constant([[0, 0, 0, 0, 1, 1]])
CHASSIS_H = _constant([[0, 0, 0, 1, 0, 0], [0, 0, 0, 0, 1, 0], [0, 0, 0, 0, 1, 1]])
HEADING_H = _constant([[0, 0, 1, 0, 0, 0]])


def wheels_to_body(v_left: float, v_right: float, track_width: float) -> tuple[float, float]:
    """docs/CONTROL_LAW.md Eq. (1): v = (v_r + v_l) / 2 [m/s], w = (v_r - v_l) / L [rad/s]."""
    return 0.5 * (v_right + v_left), (v_right - v_left) / track_width


def motion(x: np.ndarray, dt: float) -> np.ndarray:
    """The state after ``dt`` [s] of unicycle motion (Eq. 6, midpoint discretisation; see module doc):
    :func:`motion_step`'s moving components in a copy of ``x``."""
    out = x.copy()
    out[X, 0], out[Y, 0], out[THETA, 0] = motion_step(x, dt, _IDENTITY.copy())
    return out


def motion_jacobian(x: np.ndarray, dt: float) -> np.ndarray:
    """F = d motion(x, dt) / d x at ``x`` (module doc): :func:`motion_step`'s Jacobian."""
    F = _IDENTITY.copy()
    motion_step(x, dt, F)
    return F


def motion_step(x: np.ndarray, dt: float, F: np.ndarray) -> tuple[float, float, float]:
    """:func:`motion` and :func:`motion_jacobian` of ``x`` over ``dt`` [s] in one: the same
    expressions on the same floats (cos and sin of phi evaluated once for both), the Jacobian's
    seven entries written into ``F`` (identity elsewhere, kept so by the caller); returns
    (x+, y+, theta+), the components that move (v, w, b stay)."""
    item = x.item
    px, py, theta, v, w = item(X), item(Y), item(THETA), item(V), item(W)
    phi = theta + 0.5 * w * dt
    c, s = math.cos(phi), math.sin(phi)
    F[X, THETA] = -v * dt * s
    F[X, V] = dt * c
    F[X, W] = -0.5 * v * dt * dt * s
    F[Y, THETA] = v * dt * c
    F[Y, V] = dt * s
    F[Y, W] = 0.5 * v * dt * dt * c
    F[THETA, W] = dt
    return px + v * dt * c, py + v * dt * s, wrap_angle(theta + w * dt)


def process_noise(dt: float, q: ProcessNoiseConfig) -> np.ndarray:
    """Q over ``dt`` [s]: each random-walk density q [unit/sqrt(s)] adds q^2 dt of variance (diagonal,
    first order; the coupling of v and w noise into x, y, theta comes from F P F^T over the steps):
    :func:`process_noise_rate` times ``dt``."""
    return process_noise_rate(q) * dt


def process_noise_rate(q: ProcessNoiseConfig) -> np.ndarray:
    """dQ/dt: diag(q^2) [unit^2/s] of each random-walk density, so that Q = rate * dt is one numpy
    multiply (each entry q^2 * dt, the same product as written out)."""
    return np.diag(
        [q.position**2, q.position**2, q.heading**2, q.accel**2, q.angular_accel**2, q.gyro_bias**2]
    )


def gnss_position_h(x: np.ndarray, forward: float, left: float) -> np.ndarray:
    """Predicted antenna position (east, north) [m], 2 x 1."""
    east, north = gnss_position_values(x.item(X), x.item(Y), x.item(THETA), forward, left)
    return np.array([[east], [north]])


def gnss_position_jacobian(x: np.ndarray, forward: float, left: float) -> np.ndarray:
    """H of :func:`gnss_position_h`, 2 x 6: identity on (x, y), the rotated lever arm on theta."""
    H = np.zeros((2, DIM))
    H[0, X] = 1.0
    H[1, Y] = 1.0
    H[0, THETA], H[1, THETA] = gnss_position_theta_column(x.item(THETA), forward, left)
    return H


def gnss_position_values(
    px: float, py: float, theta: float, forward: float, left: float
) -> tuple[float, float]:
    """:func:`gnss_position_h` on floats: the antenna (east, north) [m] of the reference point
    (px, py) [m] at heading ``theta`` [rad]."""
    de, dn = lever_arm_offset(theta, forward, left)
    return px + de, py + dn


def gnss_position_theta_column(theta: float, forward: float, left: float) -> tuple[float, float]:
    """d(east, north) / d theta of :func:`gnss_position_values`: the rotated lever arm (module doc);
    the other columns of H are the identity on (x, y)."""
    c, s = math.cos(theta), math.sin(theta)
    return -s * forward - c * left, c * forward - s * left


def odometry_h(x: np.ndarray) -> np.ndarray:
    """Predicted (v, w), 2 x 1."""
    return np.array([[x.item(V)], [x.item(W)]])


def gyro_h(x: np.ndarray) -> np.ndarray:
    """Predicted gyro reading w + b [rad/s], 1 x 1."""
    return np.array([[x.item(W) + x.item(BIAS)]])


def chassis_h(x: np.ndarray) -> np.ndarray:
    """Predicted (v, w, w + b), 3 x 1: :func:`odometry_h` and :func:`gyro_h` stacked."""
    item = x.item
    w = item(W)
    return np.array([[item(V)], [w], [w + item(BIAS)]])


def chassis_h_into(x: np.ndarray, out: np.ndarray) -> None:
    """:func:`chassis_h` written into ``out`` (3 x 1)."""
    item = x.item
    w = item(W)
    out[0, 0], out[1, 0], out[2, 0] = item(V), w, w + item(BIAS)


def heading_h(x: np.ndarray) -> np.ndarray:
    """Predicted heading [rad], 1 x 1."""
    return np.array([[x[THETA, 0]]])


def course_h(x: np.ndarray) -> np.ndarray:
    """Predicted course over ground [rad], 1 x 1: theta, or theta + pi when v < 0 (reversing)."""
    return np.array([[course_value(x.item(THETA), x.item(V))]])


def course_value(theta: float, v: float) -> float:
    """:func:`course_h` on floats: ``theta`` [rad], or theta + pi when ``v`` [m/s] < 0."""
    return theta if v >= 0.0 else wrap_angle(theta + math.pi)


def angle_residual(z: np.ndarray, hz: np.ndarray) -> np.ndarray:
    """z - h(x) for a 1 x 1 angle measurement, wrapped to (-pi, pi]."""
    return np.array([[wrap_angle(z[0, 0] - hz[0, 0])]])
