"""The one exception type for bad input: a ValueError, one line, naming what was wrong."""
import pytest

from gcal.errors import GcalInputError
from gcal.io.methods import MethodSpec
from gcal.io.noise import Noise


def test_bad_input_is_a_value_error_library_users_can_catch():
    assert issubclass(GcalInputError, ValueError)
    with pytest.raises(ValueError, match="noise 'q' must be a positive number, got -1"):
        Noise(q=-1)


@pytest.mark.parametrize("make, words", [
    (lambda: MethodSpec("laser"), ["unknown method 'laser'", "pose, position"]),
    (lambda: MethodSpec("locked"), ["needs at least one locked joint"]),
    (lambda: Noise.parse("q=2e-6,q=3e-6"), ["--noise", "q is given twice"]),
])
def test_the_library_raises_one_line_naming_the_argument(make, words):
    with pytest.raises(GcalInputError) as caught:
        make()
    message = str(caught.value)
    assert "\n" not in message
    for w in words:
        assert w in message, message


def test_the_cli_turns_it_into_one_line_and_exit_2(cli):
    code, out, err = cli("identify", "--method", "laser")
    assert code == 2 and out == ""
    assert err.startswith("gcal: error: ") and err.count("\n") == 1 and "Traceback" not in err
