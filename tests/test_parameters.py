"""Parameter names, the storage layout and the priority order of QR (docs/model.md)."""
import pytest

from gcal.errors import GcalInputError
from gcal.factors.registry import check_layout
from gcal.model.parameters import (BASE_FRAME_NAMES, FRAME_NAMES, GEOMETRY_NAMES, INSTRUMENT_FRAME_NAMES,
                             TARGET_FRAME_NAMES, Layout, base_slice, is_angle, offset_index, platform_slice)


def test_the_42_geometry_names_in_storage_order():
    assert len(GEOMETRY_NAMES) == 42 == len(set(GEOMETRY_NAMES))
    assert GEOMETRY_NAMES[:3] == ("xA1", "yA1", "zA1") and GEOMETRY_NAMES[18:21] == ("xB1", "yB1", "zB1")
    assert GEOMETRY_NAMES[36:] == tuple(f"qoff{i}" for i in range(1, 7))
    for leg in range(6):
        assert GEOMETRY_NAMES[base_slice(leg)] == tuple(f"{c}A{leg + 1}" for c in "xyz")
        assert GEOMETRY_NAMES[platform_slice(leg)] == tuple(f"{c}B{leg + 1}" for c in "xyz")
        assert GEOMETRY_NAMES[offset_index(leg)] == f"qoff{leg + 1}"


@pytest.mark.parametrize("layout", [Layout(), Layout(measured=("gamma",)), Layout(measured=("t1off1", "t2off3")),
                                    Layout(frame=True), Layout(frame=True, target=True)])
def test_the_priority_order_is_a_permutation_of_the_names_ending_with_the_frame_coordinates(layout):
    order = layout.priority_order()
    assert sorted(order) == sorted(layout.names) and len(order) == layout.size
    assert order[-len(FRAME_NAMES):] == FRAME_NAMES
    assert order[:6] == tuple(f"qoff{i}" for i in range(1, 7))
    assert set(BASE_FRAME_NAMES) <= set(FRAME_NAMES)


def test_method_parameters_follow_the_geometry_and_have_their_indices():
    layout = Layout(measured=("gamma", "t2off3"), frame=True, target=True)
    assert layout.names[42:] == ("gamma", "t2off3") + INSTRUMENT_FRAME_NAMES + TARGET_FRAME_NAMES
    assert layout.measured_index("gamma") == 42 and layout.measured_index("t2off3") == 43
    assert layout.measured_index("t1off1") is None and Layout().measured_index("gamma") is None
    assert layout.names[layout.frame_slice] == INSTRUMENT_FRAME_NAMES
    assert layout.names[layout.target_slice] == TARGET_FRAME_NAMES
    assert Layout().frame_slice is None and Layout().target_slice is None
    assert list(layout.indices(["xA1", "gamma", "frame_x"])) == [0, 42, 47]


def test_angles_are_the_radian_parameters():
    assert [n for n in Layout(measured=("gamma", "t1off2"), frame=True, target=True).names
            if is_angle(n, "ups")] == ["gamma", "t1off2", "frame_rx", "frame_ry", "frame_rz",
                                       "target_rx", "target_ry", "target_rz"]
    # a crank's zero is an angle, a carriage's or a leg's offset a length
    assert is_angle("qoff2", "rus") and not is_angle("qoff2", "pus") and not is_angle("qoff2", "ups")


@pytest.mark.parametrize("make, words", [
    (lambda: check_layout(Layout(measured=("t3off1",))), "'t3off1' is no unknown that a measurement type declares"),
    (lambda: check_layout(Layout(measured=("t1off7",))), "for a robot of 6 legs"),
    (lambda: check_layout(Layout(measured=("offset1",))), "'offset1' is no unknown"),
    (lambda: Layout(measured=("gamma", "gamma")), "listed twice"),
    (lambda: Layout(target=True), "only with the instrument frame"),
    (lambda: Layout().index("gamma"), "unknown parameter 'gamma'"),
])
def test_bad_layouts_and_names_are_refused(make, words):
    with pytest.raises(GcalInputError, match=words):
        make()
