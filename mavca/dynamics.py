"""The jerk-driven quadrotor of Sec. III-B: eq. 2-6, integrated exactly over each control period.

The control input is the jerk u = p''' (eq. 6), held constant over a period (zero-order hold), so
position, velocity and acceleration follow a cubic in time and are integrated exactly. The
physical inputs of eq. 2 are recovered from (a, R, u) through eq. 3 and 5: the thrust
f = m e^lambda with e^lambda = |a + g|, the body rates (omega_1, omega_2) from
q = e^-lambda R^T u = [omega_2, -omega_1, lambda_dot], and omega_3 = 0 (constant heading).
The attitude R follows R' = R [omega]x, whose solution over a period is closed form.
Pure numpy: nothing here knows about rendering or worlds.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from mavca import paper

GRAVITY_VECTOR = np.array([0.0, 0.0, paper.GRAVITY])


@dataclass(frozen=True)
class MAVState:
    """Position, velocity, acceleration (inertial frame) and attitude R (body -> inertial)."""

    p: np.ndarray
    v: np.ndarray
    a: np.ndarray
    R: np.ndarray


@dataclass(frozen=True)
class PhysicalInputs:
    """Inputs of system (2) that realise a jerk: thrust f, body rates omega, lambda_dot."""

    thrust: float
    body_rates: np.ndarray
    lambda_dot: float


def hover(position: np.ndarray) -> MAVState:
    """A MAV hovering at `position`, level, heading along inertial x."""
    zero = np.zeros(3)
    return MAVState(np.asarray(position, dtype=float).copy(), zero.copy(), zero.copy(), np.eye(3))


def skew(w: np.ndarray) -> np.ndarray:
    """[w]x, the matrix of the cross product w x (.)."""
    return np.array([[0.0, -w[2], w[1]], [w[2], 0.0, -w[0]], [-w[1], w[0], 0.0]])


def so3_exp(w: np.ndarray) -> np.ndarray:
    """exp([w]x) by Rodrigues' formula."""
    theta = float(np.linalg.norm(w))
    k = skew(w)
    if theta < 1e-12:
        return np.eye(3) + k
    return np.eye(3) + np.sin(theta) / theta * k + (1.0 - np.cos(theta)) / theta**2 * (k @ k)


def thrust_direction(a: np.ndarray) -> np.ndarray:
    """R_3 = (a + g) / |a + g|, the body z-axis that eq. 2 requires for acceleration a."""
    f = a + GRAVITY_VECTOR
    return f / np.linalg.norm(f)


def physical_inputs(a: np.ndarray, R: np.ndarray, u: np.ndarray) -> PhysicalInputs:
    """Thrust and body rates that produce jerk u at acceleration a and attitude R (eq. 3, 5)."""
    e_lambda = float(np.linalg.norm(a + GRAVITY_VECTOR))
    q = R.T @ u / e_lambda  # q = [omega_2, -omega_1, lambda_dot]
    body_rates = np.array([-q[1], q[0], 0.0])
    return PhysicalInputs(paper.MASS * e_lambda, body_rates, float(q[2]))


def integrate_jerk(
    p: np.ndarray, v: np.ndarray, a: np.ndarray, u: np.ndarray, dt: float | np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Exact solution of p''' = u over dt with u constant (the triple integrator).

    dt may be a column of times (K, 1): then each output is (K, 3), the state at each time.
    """
    return (
        p + v * dt + a * dt**2 / 2.0 + u * dt**3 / 6.0,
        v + a * dt + u * dt**2 / 2.0,
        a + u * dt,
    )


def propagate_attitude(
    R: np.ndarray, a: np.ndarray, u: np.ndarray, dt: float, substeps: int = paper.ATTITUDE_SUBSTEPS
) -> np.ndarray:
    """Integrate R' = R [omega]x numerically over dt while a(t) = a + u t, omega from eq. 5.

    Each substep evaluates omega at its midpoint and applies the exact rotation exp([omega h]x);
    the result is re-orthonormalised. `step` uses the closed form `rotate_attitude` instead; this
    integrator is the reference the tests hold the closed form to.
    """
    h = dt / substeps
    for k in range(substeps):
        a_mid = a + u * (k + 0.5) * h
        R_half = R @ so3_exp(physical_inputs(a_mid, R, u).body_rates * h / 2.0)
        R = R @ so3_exp(physical_inputs(a_mid, R_half, u).body_rates * h)
    U, _, Vt = np.linalg.svd(R)
    return U @ Vt


def _cross(x: np.ndarray, y: np.ndarray) -> np.ndarray:
    """x × y of two 3-vectors: the products and differences np.cross takes, in its order (the
    same bits), without its axis handling (about 20 us a call, a tenth of a vector-env step)."""
    x0, x1, x2 = x
    y0, y1, y2 = y
    return np.array([x1 * y2 - x2 * y1, x2 * y0 - x0 * y2, x0 * y1 - x1 * y0])


def rotate_attitude(R: np.ndarray, a: np.ndarray, a_next: np.ndarray) -> np.ndarray:
    """Exact solution of R' = R [omega]x over a period of constant jerk, omega_3 = 0.

    Under constant u the thrust vector a(t) + g moves on a straight line, so its direction R_3(t)
    moves on the great circle through R_3(t0) and R_3(t1). With omega_3 = 0 the angular velocity
    R_3 x R_3' is then always along that circle's fixed normal: the attitude turns about one
    inertial axis, by the angle between the two thrust directions.
    """
    f0, f1 = a + GRAVITY_VECTOR, a_next + GRAVITY_VECTOR
    axis = _cross(f0, f1)
    s = float(np.linalg.norm(axis))
    if s < 1e-15:
        return R
    angle = np.arctan2(s, float(np.dot(f0, f1)))
    return so3_exp(axis / s * angle) @ R


def step(state: MAVState, u: np.ndarray, dt: float = paper.DT) -> tuple[MAVState, PhysicalInputs]:
    """Advance one control period under constant jerk u; return the new state and the inputs.

    Translation and attitude are both exact (triple integrator; `rotate_attitude`). The inputs
    returned are those at the start of the period (they vary within it).
    """
    u = np.asarray(u, dtype=float)
    inputs = physical_inputs(state.a, state.R, u)
    p, v, a = integrate_jerk(state.p, state.v, state.a, u, dt)
    return MAVState(p, v, a, rotate_attitude(state.R, state.a, a)), inputs
