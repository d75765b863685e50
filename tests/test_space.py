import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from tcmdp import PARAM_SPACES, Ball, ParamSpace, neighbours, param_space

finite = st.floats(-100, 100, allow_nan=False)


@st.composite
def spaces(draw, max_d=4):
    d = draw(st.integers(1, max_d))
    low = np.array(draw(st.lists(finite, min_size=d, max_size=d)))
    width = np.array(draw(st.lists(st.floats(0.01, 50), min_size=d, max_size=d)))
    frac = np.array(draw(st.lists(st.floats(0, 1), min_size=d, max_size=d)))
    return ParamSpace([f"p{k}" for k in range(d)], low, low + width, low + frac * width)


@st.composite
def space_and_point(draw):
    space = draw(spaces())
    frac = np.array(draw(st.lists(st.floats(0, 1), min_size=space.d, max_size=space.d)))
    return space, space.low + frac * space.width


balls = st.builds(Ball, st.floats(0, 2), st.sampled_from(["inf", "2"]), st.sampled_from(["normalized", "raw"]))


@given(space_and_point())
def test_normalize_round_trip(sp):
    space, psi = sp
    u = space.normalize(psi)
    assert np.all((u >= -1e-12) & (u <= 1 + 1e-12))
    np.testing.assert_allclose(space.denormalize(u), psi, rtol=1e-9, atol=1e-9)


@given(spaces(max_d=3), st.integers(2, 5))
def test_grid_endpoints_and_size(space, n):
    grid = space.grid(n)
    assert grid.shape == (n**space.d, space.d)
    np.testing.assert_array_equal(grid[0], space.low)
    np.testing.assert_array_equal(grid[-1], space.high)
    for k, axis in enumerate(space.grid_axes(n)):
        assert axis[0] == space.low[k] and axis[-1] == space.high[k]
    assert space.contains(grid)


def test_vertices_are_the_corners():
    space = ParamSpace(["a", "b"], [0, 1], [2, 3])
    assert {tuple(v) for v in space.vertices()} == {(0, 1), (0, 3), (2, 1), (2, 3)}


@settings(max_examples=200)
@given(space_and_point(), balls, st.data())
def test_step_stays_in_psi_and_within_radius(sp, ball, data):
    space, psi = sp
    x = np.array(data.draw(st.lists(st.floats(-3, 3), min_size=space.d, max_size=space.d)))
    b = ball.action_to_b(x, space.d)
    assert ball.length(space, b * ball.scale(space)) <= ball.radius * (1 + 1e-9) + 1e-12
    nxt = ball.step(space, psi, b)
    assert space.contains(nxt)
    assert ball.length(space, nxt - psi) <= ball.radius * (1 + 1e-9) + 1e-9


def test_action_to_b_maps_the_cube_corner_to_the_ball():
    inf, two = Ball(0.2, "inf"), Ball(0.2, "2")
    np.testing.assert_allclose(inf.action_to_b([1, -1], 2), [0.2, -0.2])
    np.testing.assert_allclose(two.action_to_b([1, -1], 2), [0.2 / math.sqrt(2), -0.2 / math.sqrt(2)])
    np.testing.assert_allclose(two.action_to_b([0.1, 0.0], 2), [0.02, 0.0])


def test_raw_units_move_in_physical_units():
    space = ParamSpace(["m"], [0.0], [10.0], [5.0])
    assert Ball(0.5, units="raw").step(space, [5.0], [0.5])[0] == pytest.approx(5.5)
    assert Ball(0.5, units="normalized").step(space, [5.0], [0.5])[0] == pytest.approx(10.0)


@given(sp=spaces(), ball=balls, horizon=st.integers(1, 2000), data=st.data())
@settings(max_examples=50, deadline=None)
def test_reach_bounds_the_walk_of_a_nature_that_always_pushes_one_way(sp, ball, horizon, data):
    # Pushing every dimension up from the bottom corner is the farthest an L-inf nature can go in T steps.
    reach = ball.reach(sp, horizon)
    assert np.all((0 <= reach) & (reach <= 1))
    steps = min(horizon, 50)
    psi = sp.low.copy()
    x = np.ones(sp.d) if ball.norm == "inf" else np.eye(sp.d)[data.draw(st.integers(0, sp.d - 1))]
    for _ in range(steps):
        psi = ball.step(sp, psi, ball.action_to_b(x, sp.d))
    crossed = (psi - sp.low) / sp.width
    np.testing.assert_array_less(crossed, ball.reach(sp, steps) + 1e-9)
    if ball.norm == "inf":
        np.testing.assert_allclose(crossed, ball.reach(sp, steps), atol=1e-9)


def test_reach_refuses_a_horizon_that_is_not_a_positive_integer():
    for horizon in (0, -1, 2.5, True):
        with pytest.raises(ValueError, match="horizon must be a positive integer"):
            Ball(0.1).reach(param_space("Pendulum-v1"), horizon)


def test_diameter():
    space = ParamSpace(["a", "b"], [0, 0], [3, 4])
    assert Ball(1, "inf").diameter(space) == pytest.approx(1)
    assert Ball(1, "2").diameter(space) == pytest.approx(math.sqrt(2))
    assert Ball(1, "2", "raw").diameter(space) == pytest.approx(5)
    assert Ball(1, "inf", "raw").diameter(space) == pytest.approx(4)


@settings(max_examples=50)
@given(spaces(max_d=3), st.integers(2, 5), balls)
def test_neighbours_match_brute_force(space, n, ball):
    grid = space.grid(n)
    got = neighbours(grid, space, ball)
    for g, row in enumerate(got):
        expected = [
            h for h in range(len(grid)) if ball.length(space, grid[h] - grid[g]) <= ball.radius * (1 + 1e-9) + 1e-9
        ]
        assert row.tolist() == expected
        assert g in row


def test_neighbours_on_a_regular_grid_are_the_box_of_offsets():
    space = ParamSpace(["a", "b"], [0, 0], [1, 1])
    grid = space.grid(11)
    nb = neighbours(grid, space, Ball(0.1))
    assert len(nb[0]) == 4 and len(nb[5 * 11 + 5]) == 9


def test_registry_spaces_are_valid():
    assert param_space("Hopper-v5").d == 3
    for space in PARAM_SPACES.values():
        assert space.contains(space.nominal)
    with pytest.raises(ValueError, match="Hopper-v5"):
        param_space("Hoper-v5")


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"low": [1, 0], "high": [1, 1]}, "dimension 0 .* low=1.0 >= high=1.0"),
        ({"low": [0, 2], "high": [1, 1]}, "dimension 1 .* low=2.0 >= high=1.0"),
        ({"nominal": [0.5, 1.5]}, "nominal .* dimension 1 .* nominal=1.5"),
        ({"low": [0, float("nan")]}, "low must be finite"),
        ({"low": [0, 0, 0]}, r"low must have shape \(2,\)"),
    ],
)
def test_bad_space(kwargs, message):
    with pytest.raises(ValueError, match="names must be a list of parameter names, got the string 'ab'"):
        ParamSpace("ab", [0, 0], [1, 1])
    args = {"names": ["a", "b"], "low": [0, 0], "high": [1, 1], "nominal": None} | kwargs
    with pytest.raises(ValueError, match=message):
        ParamSpace(**args)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"radius": -0.1}, "radius must be finite and >= 0, got -0.1"),
        ({"radius": float("nan")}, "radius must be finite and >= 0, got nan"),
        ({"radius": 0.1, "norm": "1"}, "norm must be one of .*got '1'"),
        ({"radius": 0.1, "units": "meters"}, "units must be one of .*got 'meters'"),
    ],
)
def test_bad_ball(kwargs, message):
    with pytest.raises(ValueError, match=message):
        Ball(**kwargs)


def test_bad_psi_and_b():
    space = ParamSpace(["a", "b"], [0, 0], [1, 1])
    ball = Ball(0.1)
    with pytest.raises(ValueError, match=r"psi must have shape \(2,\)"):
        ball.step(space, [0.5], [0, 0])
    with pytest.raises(ValueError, match=r"b must have shape \(2,\)"):
        ball.step(space, [0.5, 0.5], [0, 0, 0])
    with pytest.raises(ValueError, match="psi must be finite"):
        ball.step(space, [0.5, float("nan")], [0, 0])
    with pytest.raises(ValueError, match="psi must lie in Psi"):
        ball.step(space, [0.5, 1.5], [0, 0])
    with pytest.raises(ValueError, match="b must lie in the ball of radius 0.1"):
        ball.step(space, [0.5, 0.5], [0.2, 0])
    with pytest.raises(ValueError, match=r"adversary action must have shape \(2,\)"):
        ball.action_to_b([0.1], 2)
    with pytest.raises(ValueError, match="psi must be finite"):
        space.normalize([float("nan"), 0])
