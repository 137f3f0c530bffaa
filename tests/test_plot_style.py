"""What every figure shares: tick sizes that keep labels apart, numbers without needless exponents."""
from gcal.report.style import method_colour, short_number, tick_font


def test_tick_labels_get_smaller_as_there_are_more():
    assert tick_font(20) > tick_font(40) > tick_font(60)
    assert tick_font(30) == 8.0 and tick_font(45) == 7.0


def test_numbers_have_three_significant_digits_and_an_exponent_only_when_far_from_one():
    assert [short_number(x) for x in (0.0, 1.234, 12.34, 123.4, 0.01234, 1234.5)] == ["0", "1.23", "12.3", "123", "0.0123",
                                                                          "1234"]
    assert short_number(0.001234) == "0.00123" and short_number(2.5e6) == "2.5e+06"


def test_each_method_keeps_one_of_ten_colours():
    assert method_colour(0) == method_colour(10) and method_colour(0) != method_colour(1)
