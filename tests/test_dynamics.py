"""The jerk model against closed-form solutions and against the rigid body of eq. 2."""

import numpy as np
import pytest

from mavca import dynamics, paper


def run(state, jerks, dt=paper.DT):
    inputs = []
    for u in jerks:
        state, inp = dynamics.step(state, u, dt)
        inputs.append(inp)
    return state, inputs


def test_constant_jerk_from_rest_is_cubic():
    u = np.array([1.3, -0.7, 2.0])
    n = 50
    state, _ = run(dynamics.hover(np.zeros(3)), [u] * n)
    t = n * paper.DT
    np.testing.assert_allclose(state.p, u * t**3 / 6.0, atol=1e-9)
    np.testing.assert_allclose(state.v, u * t**2 / 2.0, atol=1e-9)
    np.testing.assert_allclose(state.a, u * t, atol=1e-9)


def test_heading_is_kept_by_omega3_zero():
    """A pure sideways manoeuvre rolls the MAV but leaves body x in the x-z plane."""
    state = dynamics.hover(np.zeros(3))
    for k, u in enumerate([np.array([0.0, 2.0, 0.0])] * 5 + [np.array([0.0, -2.0, 0.0])] * 5):
        state, _ = dynamics.step(state, u)
        assert abs(state.R[1, 0]) < 1e-12  # no yaw: body x has no y component
        if k == 4:
            assert state.R[1, 2] == pytest.approx(2.0 / np.hypot(2.0, paper.GRAVITY))  # rolled
    np.testing.assert_allclose(state.R, np.eye(3), atol=1e-12)  # a = 0 again: level


def test_hover_stays_put_with_thrust_mg():
    p0 = np.array([1.0, -2.0, 0.5])
    state, inputs = run(dynamics.hover(p0), [np.zeros(3)] * 100)
    np.testing.assert_array_equal(state.p, p0)
    np.testing.assert_allclose(state.R, np.eye(3), atol=1e-12)
    for inp in inputs:
        assert inp.thrust == pytest.approx(paper.MASS * paper.GRAVITY)
        np.testing.assert_array_equal(inp.body_rates, 0.0)


def random_jerks(n, seed):
    rng = np.random.default_rng(seed)
    return rng.uniform(-paper.J_MAX, paper.J_MAX, size=(n, 3))


def test_attitude_stays_orthonormal_and_consistent_with_thrust_direction():
    state = dynamics.hover(np.zeros(3))
    for k, u in enumerate(random_jerks(300, seed=1)):
        if k % 10 == 0:  # the closed form against sub-stepped integration of R' = R[w]x
            R_num = dynamics.propagate_attitude(state.R, state.a, u, paper.DT, substeps=50)
            R_exact = dynamics.rotate_attitude(state.R, state.a, state.a + u * paper.DT)
            np.testing.assert_allclose(R_num, R_exact, atol=1e-8)
        state, inputs = dynamics.step(state, u)
        np.testing.assert_allclose(state.R.T @ state.R, np.eye(3), atol=1e-12)
        assert np.linalg.det(state.R) == pytest.approx(1.0)
        np.testing.assert_allclose(state.R[:, 2], dynamics.thrust_direction(state.a), atol=1e-12)
        assert inputs.thrust > 0
        assert inputs.body_rates[2] == 0.0


def rigid_body_rhs(x, u):
    """System (2) with f = m e^lambda and the inputs recovered by eq. 5 from its own state."""
    v, R, lam = x[3:6], x[6:15].reshape(3, 3), x[15]
    a = np.exp(lam) * R[:, 2] - dynamics.GRAVITY_VECTOR  # f/m R_3 - g
    inp = dynamics.physical_inputs(a, R, u)
    dR = R @ dynamics.skew(inp.body_rates)
    return np.concatenate([v, a, dR.ravel(), [inp.lambda_dot]])


def test_recovered_inputs_drive_eq2_along_the_jerk_trajectory():
    """Integrate eq. 2 (RK4, fine step) with f, omega recovered from u: same path as p''' = u."""
    jerks = random_jerks(40, seed=2)
    state = dynamics.hover(np.zeros(3))
    x = np.concatenate([state.p, state.v, state.R.ravel(), [np.log(paper.GRAVITY)]])
    h = paper.DT / 200
    for u in jerks:
        state, _ = dynamics.step(state, u)
        for _ in range(200):
            k1 = rigid_body_rhs(x, u)
            k2 = rigid_body_rhs(x + h / 2 * k1, u)
            k3 = rigid_body_rhs(x + h / 2 * k2, u)
            k4 = rigid_body_rhs(x + h * k3, u)
            x = x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4)
        np.testing.assert_allclose(x[0:3], state.p, atol=1e-6)
        np.testing.assert_allclose(x[3:6], state.v, atol=1e-6)
        np.testing.assert_allclose(x[6:15].reshape(3, 3)[:, 2], state.R[:, 2], atol=1e-6)


def test_thrust_matches_eq3_for_a_climb():
    state = dynamics.hover(np.zeros(3))
    state, _ = dynamics.step(state, np.array([0.0, 0.0, 2.0]))
    _, inputs = dynamics.step(state, np.zeros(3))
    assert inputs.thrust == pytest.approx(paper.MASS * (paper.GRAVITY + 2.0 * paper.DT))
