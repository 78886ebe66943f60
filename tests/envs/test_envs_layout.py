"""Layout parsing, validation errors, suites and generators."""

import pytest

from envs import generators
from envs.layout import parse_layout, shortest_path
from envs.suites import format_suite, load_suite, parse_suite

GOOD = """
*******
*S.L.G*
*.....*
*******
"""


@pytest.mark.parametrize("text, fragment", [
    ("*****\n*S.G*\n****", "row 2: has 4 cells but row 0 has 5"),
    ("*****\n*S?G*\n*****", "row 1 col 2: unknown glyph '?'"),
    ("*****\n*..G*\n*****", "has no spawn"),
    ("*****\n*S..*\n*****", "has no goal"),
    ("******\n*S.GG*\n******", "row 1 col 4: second goal"),
    ("*****\n*S.G.\n*****", "row 1 col 4: border cell is 'floor'"),
    ("*******\n*S.L.G*\n*******", "row 1 col 5: goal is unreachable from the spawn at row 1 col 1"),
    ("*******\n*S.~.G*\n*******", "without crossing lava or water"),
    ("", "is empty"),
])
def test_malformed_layouts_name_the_problem(text, fragment):
    with pytest.raises(ValueError) as info:
        parse_layout(text, name="bad")
    assert fragment in str(info.value)
    assert "'bad'" in str(info.value)


def test_bridge_makes_a_hazard_crossable():
    layout = parse_layout("*******\n*S.=.G*\n*******")
    assert layout.demo == ((1, 1), (1, 2), (1, 3), (1, 4), (1, 5))


def test_default_demo_is_the_shortest_safe_path():
    layout = parse_layout(GOOD)
    assert layout.demo[0] == layout.spawns[0] and layout.demo[-1] == layout.goal
    assert (1, 3) not in layout.demo  # lava avoided
    assert len(layout.demo) == len(shortest_path(layout, layout.spawns[0], layout.goal)) == 7


@pytest.mark.parametrize("demo, fragment", [
    ([(1, 1), (1, 2), (1, 4), (1, 5)], "not adjacent"),
    ([(1, 1), (1, 2), (1, 3), (1, 4), (1, 5)], "not a safe floor cell"),
    ([(2, 1), (2, 2)], "does not start on a spawn"),
    ([(1, 1), (1, 2)], "does not end on the goal"),
])
def test_recorded_demo_is_checked(demo, fragment):
    with pytest.raises(ValueError, match=fragment):
        parse_layout(GOOD, demo=demo)


def test_recorded_demo_is_kept():
    demo = [(1, 1), (2, 1), (2, 2), (2, 3), (2, 4), (2, 5), (1, 5)]
    assert parse_layout(GOOD, demo=demo).demo == tuple(demo)


@pytest.mark.parametrize("suite, count", [("course-train", 20), ("course-train-200", 200),
                                          ("course-test", 10), ("course-test-100", 100),
                                          ("labmaze-static", 1), ("labmaze-test-20", 20)])
def test_shipped_suites(suite, count):
    layouts = load_suite(suite)
    assert len(layouts) == count
    assert len({lay.text() for lay in layouts}) == count


@pytest.mark.parametrize("test_suite, train_suites", [
    ("course-test", ("course-train", "course-train-200")),
    ("course-test-100", ("course-train", "course-train-200")),
    ("labmaze-test-20", ("labmaze-static",))])
def test_held_out_suites_share_no_grid_with_training(test_suite, train_suites):
    train = {lay.text() for name in train_suites for lay in load_suite(name)}
    assert not train & {lay.text() for lay in load_suite(test_suite)}  # grids, not names


def test_labmaze_test_layouts_are_at_least_15_by_15():
    shapes = [lay.shape for lay in load_suite("labmaze-test-20")]
    assert min(h for h, _ in shapes) >= 15 and min(w for _, w in shapes) >= 15
    assert len(set(shapes)) > 1  # sizes vary (15, 17, 19)


def test_suite_round_trip_keeps_demos():
    layouts = load_suite("course-train")[:3]
    again = parse_suite(format_suite(layouts))
    assert [(a.rows, a.demo, a.name) for a in again] == [(b.rows, b.demo, b.name) for b in layouts]


def test_suite_errors():
    with pytest.raises(ValueError, match="unknown"):
        load_suite("no-such-suite")
    with pytest.raises(ValueError, match="line 1: text before"):
        parse_suite("*****\n")
    with pytest.raises(ValueError, match="row,col"):
        parse_suite("=== x\ndemo: 1;1\n*****\n*S.G*\n*****\n")


def test_generators_are_seeded():
    assert generators.course(3).rows == generators.course(3).rows
    assert generators.course(3).rows != generators.course(4).rows
    assert generators.labmaze_layout(2).rows == generators.labmaze_layout(2).rows


def test_courses_have_rooms_doorways_and_goal_at_the_end():
    for seed in range(10):
        layout = generators.course(seed)
        rows, cols = layout.shape
        assert layout.goal[1] == cols - 2 and layout.spawns[0][1] == 1
        walls = [c for c in range(1, cols - 1)
                 if sum(layout.rows[r][c] == "*" for r in range(1, rows - 1)) == rows - 3]
        assert 2 <= len(walls) <= 3  # 3-4 rooms: walls with exactly one doorway


def test_labmaze_layout_has_goal_and_apples():
    layout = generators.labmaze_layout(1, apples=4)
    assert len(layout.cells("a")) == 4 and len(layout.cells("G")) == 1


def test_a_suite_is_parsed_once_per_file_version_and_each_load_is_a_new_list(tmp_path):
    path = tmp_path / "mine.txt"
    path.write_text(format_suite([parse_layout(GOOD, name="a")]))
    first = load_suite(str(path))
    first.append("not a layout")  # a caller's list is its own
    again = load_suite(str(path))
    assert [l.name for l in again] == ["a"] and again[0] is first[0]
    # an edited file (another size and modification time) is read again
    path.write_text(format_suite([parse_layout(GOOD, name="b"), parse_layout(GOOD, name="c")]))
    assert [l.name for l in load_suite(str(path))] == ["b", "c"]
