"""The one exception type for bad user input.

The CLI turns a :class:`GcalInputError` into one line on stderr and exit
status 2. It subclasses ``ValueError`` so library users can catch either.
"""


class GcalInputError(ValueError):
    """Bad input from a user: a file, an option or an argument."""
