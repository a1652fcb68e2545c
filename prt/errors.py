"""The one error class for user mistakes.

Anything the user can cause (a missing file, a bad flag value, NaN pixels, a degenerate
mesh) raises :class:`PrtError` with a one-line message naming the argument, the value and
the likely cause. The CLI catches it and prints ``prt: error: <message>`` with exit code 1.
Internal invariants use ``assert``.
"""


class PrtError(Exception):
    """A user-facing error: bad input, bad parameters, unreadable or corrupt files."""
