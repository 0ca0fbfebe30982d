"""The plan on what the camera has seen: what it blocks, what it forgets, and its window DP."""

from __future__ import annotations

import numpy as np
import pytest
from scipy import ndimage
from test_expert import _fly, _gap_world  # tests/, on sys.path as pytest runs them

from mavca.expert import (
    EXPERT_CLEARANCE,
    EXPERT_STRIDE,
    Expert,
    Plan,
    _dynamic_programme,
)
from mavca.seen import SeenExpert, SeenPlan, check_sight, make_expert

LEVEL = np.eye(3)  # attitude: body axes = inertial axes, the camera looks along +x


def test_the_seen_cells_are_blocked_for_the_privileged_plan_too():
    world = _gap_world(4.0)
    seen, full = SeenPlan(world, clearance_gain=12.0), Plan(world, clearance_gain=12.0)
    for x in (0.0, 5.0, 10.0):
        seen.observe(np.array([x, 0.0, 0.0]), LEVEL)
    assert seen.seen.any()
    assert not (seen.seen & full.free).any()  # a hit lies on a primitive: within its inflation


def test_the_wall_ahead_is_seen_and_what_it_hides_is_not():
    world = _gap_world(4.0)
    plan = SeenPlan(world, clearance_gain=12.0)
    plan.observe(np.array([8.0, 0.0, 0.0]), LEVEL)
    face = plan.index(np.array([14.5, 0.0, 0.0]))  # 0.3 m before the wall's face at 14.8
    behind = plan.index(np.array([15.5, 0.0, 0.0]))  # 0.3 m behind its back at 15.2
    assert plan.seen[face] and np.isinf(plan.cost_to_go[face])
    assert not plan.seen[behind] and not Plan(world).free[behind]


def test_frame_forgets_what_left_the_view_and_seen_keeps_it():
    world = _gap_world(4.0)
    keep = SeenPlan(world, clearance_gain=12.0, memory=True)
    forget = SeenPlan(world, clearance_gain=12.0, memory=False)
    turned = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])  # looks along +y
    for plan in (keep, forget):
        plan.observe(np.array([8.0, 0.0, 0.0]), LEVEL)
        plan.observe(np.array([8.0, 0.0, 0.0]), turned)
    face = keep.index(np.array([14.5, 0.0, 0.0]))
    assert keep.seen[face] and not forget.seen[face]


def test_the_window_programme_equals_the_full_one_on_the_same_cells():
    world = _gap_world(4.0)
    plan = SeenPlan(world, clearance_gain=12.0)
    for x in (0.0, 4.0):
        plan.observe(np.array([x, 0.5, 0.2]), LEVEL)
    xs, ys, zs = plan.axes
    free = ~plan.seen
    room = ndimage.distance_transform_edt(free) * plan.resolution
    cell = plan._base + 12.0 * np.maximum(0.0, 1.0 - room / EXPERT_CLEARANCE)
    cost, _ = _dynamic_programme(free, cell, xs, world.x_max, plan.resolution, EXPERT_STRIDE)
    i0 = plan.index(np.array([4.0, 0.0, 0.0]))[0] - 1
    assert np.allclose(plan.cost_to_go[i0:], cost[i0:], rtol=1e-12, atol=1e-9)
    assert np.array_equal(np.isinf(plan.cost_to_go[i0:]), np.isinf(cost[i0:]))


def test_a_bad_sight_names_the_valid_ones():
    with pytest.raises(ValueError, match="world.*seen.*frame"):
        check_sight("map")
    with pytest.raises(ValueError, match="sight"):
        make_expert(sight="all")
    assert type(make_expert()) is Expert and not make_expert(sight="frame").memory
    assert isinstance(make_expert(sight="seen", temperature=0.0), SeenExpert)


def test_each_episode_starts_with_nothing_seen():
    world = _gap_world(4.0)
    expert = make_expert(sight="seen")
    info = {"world": world, "position": np.array([8.0, 0.0, 0.0]), "rotation": LEVEL,
            "velocity": np.array([2.0, 0, 0]), "acceleration": np.zeros(3),
            "v_d": np.array([2.0, 0, 0]), "reference": np.array([8.0, 0, 0])}  # fmt: skip
    expert.reset(world)
    expert.act({}, info)
    assert expert.plan(world).seen.any()
    expert.reset(world)
    assert not expert.plan(world).seen.any()


@pytest.mark.slow
@pytest.mark.parametrize("sight", ["seen", "frame"])
def test_the_expert_on_what_it_sees_flies_through_the_gap(sight):
    run = _fly(_gap_world(-4.0), 2.0, 0, make=lambda: make_expert(sight=sight))
    assert not run["collision"] and not run["deviation"]
    near = run["path"][np.argmin(np.abs(run["path"][:, 0] - 15.0))]
    assert abs(near[1] + 4.0) < 1.5
