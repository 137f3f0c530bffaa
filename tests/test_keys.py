"""GTSAM keys of the calibration graph: one letter per kind of variable, the index carried through."""
import gtsam

from gcal.factors import keys


def test_each_kind_of_variable_has_its_letter_and_index():
    for k in (0, 1, 17, 999):
        s = gtsam.Symbol(keys.pose(k))
        assert (chr(s.chr()), s.index()) == ("x", k)
        s = gtsam.Symbol(keys.lock_set(k))
        assert (chr(s.chr()), s.index()) == ("l", k)
    g = gtsam.Symbol(keys.GEOMETRY)
    assert (chr(g.chr()), g.index()) == ("g", 0)


def test_keys_of_different_variables_never_collide():
    used = [keys.GEOMETRY] + [keys.pose(k) for k in range(500)] + [keys.lock_set(s) for s in range(50)]
    assert len(set(used)) == len(used)
