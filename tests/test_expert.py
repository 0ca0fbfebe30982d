"""The privileged expert: its plan on scenes with a known answer, and flights that succeed."""

from __future__ import annotations

import numpy as np
import pytest

from mavca import paper
from mavca.envs import TeleopEnv
from mavca.expert import Expert, Plan, obstacles
from mavca.worlds import scenes
from mavca.worlds.primitives import Primitive, World

X_MAX = 40.0


def _gap_world(gap_y: float) -> World:
    """A short corridor with one full-height wall at x = 15 and a 3 m gap centred at gap_y."""
    shell = scenes.corridor_shell(*scenes.EMPTY_MATERIALS)
    w, z = scenes.CORRIDOR_HALF_WIDTH, (paper.FLOOR_Z + scenes.CEILING_Z) / 2
    h = paper.CORRIDOR_HEIGHT / 2
    g0, g1 = gap_y - 1.5, gap_y + 1.5
    wall = (
        Primitive("box", (15.0, (-w + g0) / 2, z), (0.2, (g0 + w) / 2, h)),
        Primitive("box", (15.0, (g1 + w) / 2, z), (0.2, (w - g1) / 2, h)),
    )
    return World("gap", tuple(shell) + wall, scenes.CORRIDOR_BOUNDS, X_MAX)


def test_plan_goes_through_the_gap_and_back_to_the_line():
    plan = Plan(_gap_world(4.0))
    at_wall = plan.ahead(np.zeros(3), 15.0)
    assert abs(at_wall[1] - 4.0) <= 1.0 and abs(at_wall[2]) <= 1.0
    end = plan.ahead(np.zeros(3), X_MAX - 0.5)
    assert abs(end[1]) <= 0.5 and abs(end[2]) <= 0.5  # the line is cheaper: it comes back
    assert np.isinf(plan.cost_to_go[plan.index(np.array([15.0, 0.0, 0.0]))])  # the wall


def _state(world: World, position, velocity) -> dict:
    """The info an expert reads at one step: at rest in acceleration, at 2 m/s along x, the
    reference abreast of the MAV on the line."""
    return {
        "world": world,
        "position": np.array(position, float),
        "velocity": np.array(velocity, float),
        "acceleration": np.zeros(3),
        "v_d": np.array([2.0, 0.0, 0.0]),
        "reference": np.array([position[0], 0.0, 0.0]),
    }


def _fly(world: World, v_d: float, seed: int, **kwargs) -> dict:
    env = TeleopEnv(v_d=v_d, image_size=(9, 16), world=world)
    obs, info = env.reset(seed=seed)
    expert, path, done = Expert(**kwargs), [], False
    while not done:
        obs, _, terminated, truncated, info = env.step(expert.act(obs, info))
        path.append(info["position"])
        done = terminated or truncated
    env.close()
    return {
        "collision": info["collision"],
        "deviation": info["deviation_exceeded"],
        "path": np.array(path),
    }


@pytest.mark.slow
def test_expert_flies_through_the_gap_at_every_speed():
    world = _gap_world(-4.0)
    for v_d, seed in zip(paper.EVAL_SPEEDS, (0, 1, 2), strict=True):
        run = _fly(world, v_d, seed)
        assert not run["collision"] and not run["deviation"], v_d
        near = run["path"][np.argmin(np.abs(run["path"][:, 0] - 15.0))]
        assert abs(near[1] + 4.0) < 1.5


def test_expert_needs_the_world():
    with pytest.raises(ValueError, match="world"):
        Expert().act({}, {"position": np.zeros(3)})


def test_temperature_zero_takes_one_candidate_and_any_temperature_heads_for_the_gap():
    from mavca.expert import EXPERT_LEVELS

    info = _state(_gap_world(-4.0), [4.0, 0.0, 0.0], [2.0, 0.0, 0.0])
    argmin = Expert(temperature=0.0).act({}, info)
    assert all(np.isclose(argmin[1:, None], EXPERT_LEVELS).any(axis=1))
    for t in (0.0, 2.0, 6.0):  # towards the gap at y = -4
        assert Expert(temperature=t).act({}, info)[1] < -0.1
    with pytest.raises(ValueError, match="temperature must be >= 0"):
        Expert(temperature=-1.0)
    with pytest.raises(ValueError, match="clearance_gain must be >= 0"):
        Expert(clearance_gain=-1.0)


def test_clearance_is_the_room_beyond_radius_and_margin():
    """The floor lies 2 m below the line; cells within MAV radius + margin (0.6 m) of it are
    blocked, the nearest at z = -1.5 on the 0.5 m grid: 1.5 m of room on the line, 2.5 m a metre
    above it, none inside the wall, 1 m in the 3 m gap's centre (its edges 1.5 m away, blocked
    0.5 m from them)."""
    plan = Plan(_gap_world(4.0))
    pts = np.array([[5.0, 0.0, 0.0], [5.0, 0.0, 1.0], [15.0, 0.0, 0.0], [15.0, 4.0, 0.0]])
    assert np.allclose(plan.clearance_at(pts), [1.5, 2.5, 0.0, 1.0])


def test_the_path_advances_one_cell_a_step_through_the_gap():
    plan = Plan(_gap_world(4.0))
    path = plan.path(np.zeros(3), 60)
    assert len(path) == 61 and np.allclose(np.diff(path[:, 0]), plan.resolution)
    at_wall = path[np.argmin(np.abs(path[:, 0] - 15.0))]
    assert np.allclose(at_wall, plan.ahead(np.zeros(3), 15.0))
    assert abs(at_wall[1] - 4.0) <= 1.0
    assert len(plan.path(np.array([X_MAX - 1.0, 0.0, 0.0]), 60)) < 61  # stops at the grid's end


def test_room_from_obstacles_only_leaves_the_line_free_of_penalty():
    """Known answer: in an empty corridor with only placed obstacles counting for room, every
    cell costs 1 + distance to the line (+ the side bias, 0 on it), so the cost-to-go on the
    line is the distance left to the goal. Counting the floor, a cell 1 m below the line costs
    clearance_gain * (1 - 0.5 / 1.5) more per metre (0.5 m of room: the floor's blocked cells
    begin at z = -1.5, under the 1.5 m threshold)."""
    shell = tuple(scenes.corridor_shell(*scenes.EMPTY_MATERIALS))
    world = World("open", shell, scenes.CORRIDOR_BOUNDS, X_MAX)
    assert obstacles(world).primitives == ()
    assert len(obstacles(_gap_world(4.0)).primitives) == 2  # the wall's two boxes stay
    free_room = Plan(world, clearance_gain=12.0, structure_clearance=False)
    on_line = free_room.cost_at(np.array([[10.0, 0.0, 0.0], [30.0, 0.0, 0.0]]))
    assert np.allclose(on_line, [X_MAX - 10.0, X_MAX - 30.0])
    below = np.array([[39.0, 0.0, -1.0]])  # one cell-pair's worth from the goal: no detour
    floor_room = Plan(world, clearance_gain=12.0)
    extra = floor_room.cost_at(below) - free_room.cost_at(below)
    assert np.allclose(extra, 1.0 * 12.0 * (1.0 - 0.5 / 1.5))


def test_path_gain_holds_the_line_where_the_cost_to_go_alone_climbs():
    """The "switch" candidates scored by the cost-to-go plus 0.3 m^-2 times their squared
    distance to the plan's path (room from obstacles only) stay near the line of an empty
    corridor, and still fly the gap world."""
    shell = tuple(scenes.corridor_shell(*scenes.EMPTY_MATERIALS))
    world = World("open", shell, scenes.CORRIDOR_BOUNDS, X_MAX)
    kwargs = {"clearance_gain": 12.0, "path_gain": 0.3, "structure_clearance": False}
    flight = _fly(world, 2.0, 0, **kwargs)
    settled = flight["path"][int(10.0 * paper.F_S) :, 1:]
    assert not flight["collision"] and np.abs(settled).mean(axis=0).max() < 0.3
    gap = _fly(_gap_world(-4.0), 3.0, 1, **kwargs)
    assert not (gap["collision"] or gap["deviation"])
    with pytest.raises(ValueError, match="path_gain must be >= 0"):
        Expert(path_gain=-1.0)


def test_the_path_term_can_be_kept_to_open_space():
    """With room from placed obstacles only, an empty corridor has room everywhere (inf: there
    is nothing to measure it to), so a path term kept to where the room is >= 1.5 m gives the
    same label as one counted everywhere; in the gap world the room is the distance to the
    wall's blocked cells, which begin at x = 14.5 (within 0.6 m of its face at 14.8): 1.5 m at
    x = 13 on the line, 9.5 m at x = 5."""
    shell = tuple(scenes.corridor_shell(*scenes.EMPTY_MATERIALS))
    world = World("open", shell, scenes.CORRIDOR_BOUNDS, X_MAX)
    plan = Plan(world, clearance_gain=12.0, structure_clearance=False)
    assert np.isinf(plan.room_at(np.array([[10.0, 0.0, -1.0]]))).all()
    assert np.allclose(Plan(world).room_at(np.array([[5.0, 0.0, 0.0]])), 1.5)  # the floor
    gap = Plan(_gap_world(4.0), structure_clearance=False)
    assert np.allclose(gap.room_at(np.array([[13.0, 0.0, 0.0], [5.0, 0.0, 0.0]])), [1.5, 9.5])
    info = _state(world, [8.0, 0.5, 1.0], [2.0, 0.0, 0.3])
    kwargs = {"clearance_gain": 12.0, "path_gain": 0.3, "structure_clearance": False}
    everywhere = Expert(**kwargs).act({}, info)
    assert np.array_equal(Expert(path_room=1.5, **kwargs).act({}, info), everywhere)
    assert not np.array_equal(Expert(**{**kwargs, "path_gain": 0.0}).act({}, info), everywhere)
    with pytest.raises(ValueError, match="path_room must be >= 0"):
        Expert(path_room=-1.0)
