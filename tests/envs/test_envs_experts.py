"""The experts' direction fields and their corner-cutting lookahead."""

from envs.actions import FORWARD, TURN_LEFT, TURN_RIGHT
from envs.experts import CellPolicy, cell_centre, compute_fields
from envs.layout import parse_layout

ROOM = parse_layout("*******\n*S....*\n*.....*\n*....G*\n*******")
CORNER = parse_layout("*****\n*S..*\n***.*\n*G..*\n*****")


def test_pi_t_follows_the_demonstration_and_returns_to_it():
    fields = compute_fields(ROOM)
    demo = ROOM.demo
    for k, cell in enumerate(demo[:-1]):
        assert tuple(fields.demo_target[cell]) == demo[k + 1]
    off = (3, 1)  # not on the demonstration (which runs along row 1, then down column 5)
    assert off not in demo
    target = tuple(fields.demo_target[off])
    assert abs(target[0] - off[0]) + abs(target[1] - off[1]) == 1  # one step towards it


def test_lookahead_aims_further_in_the_open_but_not_through_walls():
    open_room = CellPolicy(ROOM, lookahead=3)
    step_by_step = CellPolicy(ROOM, lookahead=1)
    start = cell_centre((1, 1), 5, 1.0)
    assert step_by_step.target_cell(start) == (1, 2)
    assert open_room.target_cell(start) == (1, 4)  # three cells along the demonstration
    corner = CellPolicy(CORNER, lookahead=3)
    # The path turns down at (1, 3) and back left at (3, 3) around the wall at (2, 1)-(2, 2):
    # no aim may cut through it.
    assert corner.target_cell(cell_centre((1, 2), 5, 1.0)) == (1, 3)
    assert corner.target_cell(cell_centre((1, 3), 5, 1.0)) == (3, 3)
    assert corner.target_cell(cell_centre((2, 3), 5, 1.0)) == (3, 3)


def test_steering_turns_towards_the_target():
    policy = CellPolicy(ROOM, lookahead=1)
    start = cell_centre((1, 1), 5, 1.0)
    assert policy(start, 0.0) == FORWARD            # facing +x, target straight ahead
    assert policy(start, 1.5) == TURN_RIGHT          # facing +y: turn right (clockwise)
    assert policy(start, -1.5) == TURN_LEFT


def test_fields_are_computed_once_per_layout_and_cannot_be_changed():
    import numpy as np
    import pytest

    fields = compute_fields(ROOM)
    assert compute_fields(parse_layout("\n".join(ROOM.rows))) is fields  # an equal layout
    assert compute_fields(ROOM, lookahead=1) is not fields
    with pytest.raises(ValueError, match="read-only"):
        fields.demo_target[1, 1] = (0, 0)  # one env would change every other env's expert
    assert isinstance(fields.geodesic_ahead, np.ndarray)
