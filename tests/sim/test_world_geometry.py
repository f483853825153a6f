"""Floor geometry: signed distances, pushing a disc out, rays and shadow lines."""

from __future__ import annotations

import math

import numpy as np
import pytest

from sim.world_geometry import Box, Circle, Scene, Segment


def test_signed_distances():
    assert Circle(0, 0, 10).distance_mm(13, 4) == pytest.approx(math.hypot(13, 4) - 10)
    assert Circle(0, 0, 10).distance_mm(5, 0) == pytest.approx(-5)
    box = Box(0, 0, 10, 20)
    assert box.distance_mm(13, 24) == pytest.approx(5)
    assert box.distance_mm(2, 10) == pytest.approx(-2)
    assert Segment(0, 0, 10, 0).distance_mm(5, -3) == pytest.approx(3)
    assert Segment(0, 0, 10, 0).distance_mm(13, 4) == pytest.approx(5)


@pytest.mark.parametrize(
    "shape", [Circle(0, 0, 10), Box(-10, -10, 10, 10), Segment(-10, 10, 10, 10)]
)
def test_push_out_touches_from_the_side_the_disc_came_from(shape):
    x, y = shape.push_out(1.0, 15.0, 6.0)
    assert shape.distance_mm(x, y) == pytest.approx(6.0)
    assert y > 10
    assert shape.push_out(0.0, 30.0, 6.0) is None


def test_box_push_out_from_inside_takes_the_nearest_face():
    x, y = Box(0, 0, 100, 20).push_out(50, 3, 5)
    assert (x, y) == pytest.approx((50, -5))


def test_scene_clearance_push_out_and_walls():
    scene = Scene(100, 50, (Circle(50, 25, 5),))
    assert scene.clearance_mm(10, 25) == pytest.approx(10)
    assert scene.clearance_mm(40, 25) == pytest.approx(5)
    x, y, moved = scene.push_out(2, 48, 5)
    assert moved and (x, y) == pytest.approx((5, 45))
    assert scene.push_out(20, 20, 5) == (20, 20, False)


def test_rays_hit_the_first_surface():
    scene = Scene(100, 100, (Circle(50, 50, 10), Segment(80, 0, 80, 100), Box(10, 40, 20, 60)))
    origins = np.array([[30.0, 50.0], [30.0, 50.0], [30.0, 50.0], [50.0, 90.0]])
    dirs = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, 1.0]])
    np.testing.assert_allclose(scene.cast(origins, dirs), [10.0, 10.0, 50.0, 10.0])
    d = scene.cast(np.array([[50.0, 75.0]]), np.array([[1.0, 0.0]]))
    assert d[0] == pytest.approx(30.0)


def test_blocked_lines():
    scene = Scene(100, 100, (Circle(50, 50, 10),))
    starts = np.array([[10.0, 50.0], [10.0, 80.0], [10.0, 50.0]])
    ends = np.array([[90.0, 50.0], [90.0, 80.0], [35.0, 50.0]])
    assert scene.blocked(starts, ends).tolist() == [True, False, False]
    assert scene.blocked(starts[0], ends[0])  # one line as 1-D points


def test_shapes_refuse_nonsense():
    with pytest.raises(ValueError, match="r_mm"):
        Circle(0, 0, 0)
    with pytest.raises(ValueError, match="x0_mm < x1_mm"):
        Box(5, 0, 1, 1)
    with pytest.raises(ValueError, match="distinct"):
        Segment(1, 1, 1, 1)
    with pytest.raises(ValueError, match="finite"):
        Circle(math.nan, 0, 1)


LONE = Scene(
    1000.0,
    750.0,
    (Box(300.0, 300.0, 500.0, 400.0), Segment(700.0, 100.0, 700.0, 600.0), Circle(850, 650, 20)),
)


@pytest.mark.parametrize(
    ("x", "y", "normal", "gap", "budget"),
    [
        (400.0, 28.0, (0.0, -1.0), 0.5, 300.0 - 28.0 - 27.5),  # the floor wall; the box above
        (400.0, 299.0 - 27.5, (0.0, 1.0), 1.0, 100.0),  # under the box: its face ends 100 away
        (701.0 + 27.5, 300.0, (-1.0, 0.0), 1.0, 200.0),  # right of the segment, 200 from an end
    ],
    ids=["arena wall", "box face", "segment"],
)
def test_the_lone_straight_wall_and_how_far_the_body_may_go(x, y, normal, gap, budget):
    wall = LONE.lone_wall(x, y, 27.5, 2.0)
    assert wall is not None
    assert (wall.nx, wall.ny) == pytest.approx(normal)
    assert wall.gap_mm == pytest.approx(gap) and wall.budget_mm == pytest.approx(budget)


@pytest.mark.parametrize(
    ("x", "y"),
    [
        (500.0, 375.0),  # nothing within reach
        (28.0, 28.0),  # an arena corner: two walls
        (500.0 + 20.0, 400.0 + 20.0),  # off the box's corner: curved
        (700.0, 600.0 + 28.0),  # beyond the segment's end: curved
        (850.0, 650.0 - 48.0),  # at the post
    ],
    ids=["free", "corner", "box corner", "segment end", "post"],
)
def test_no_lone_wall_where_the_contact_is_curved_or_double(x, y):
    assert LONE.lone_wall(x, y, 27.5, 2.0) is None
