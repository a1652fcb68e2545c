"""The error classes for user mistakes.

Anything the user can cause (a missing file, a bad parameter value, NaN pixels, a
degenerate mesh) raises :class:`PrtError` with a one-line message naming the argument, the
value and the likely cause. The CLI catches it and prints ``prt: error: <message>`` with
exit code 1. Internal invariants use ``assert``.

A bad value of a named library parameter raises :class:`ParamError`, which keeps the
parameter's name apart from the rest of the message: the library speaks of ``samples``,
and the CLI (only it) says ``--samples`` instead, and a scene file error points at the
``samples`` key's line.
"""

from __future__ import annotations


class PrtError(Exception):
    """A user-facing error: bad input, bad parameters, unreadable or corrupt files."""


class ParamError(PrtError):
    """A bad value of one named parameter.

    Parameters
    ----------
    param : str
        The library's name of the parameter (``"samples"``, ``"order"``, ...).
    detail : str
        The rest of the message, e.g. ``"must be a positive integer, got 0"``; the
        message is ``f"{param} {detail}"``.
    """

    def __init__(self, param: str, detail: str) -> None:
        self.param = str(param)
        self.detail = str(detail)
        super().__init__(f"{self.param} {self.detail}")

    def renamed(self, name: str) -> str:
        """The same message about the parameter called ``name`` (a flag, a scene key)."""
        return f"{name} {self.detail}"


def interrupted(exc: BaseException) -> bool:
    """Whether ``exc`` is a Ctrl-C (``KeyboardInterrupt``) or was raised by cleanup code
    while one unwound the stack (found along ``__context__``): a library's ``finally``
    that fails on the state the interrupt left (zipfile closing a half-open member)
    replaces the interrupt with its own error, and the user still pressed Ctrl-C."""
    seen = set()
    link: BaseException | None = exc
    while link is not None and id(link) not in seen:
        if isinstance(link, KeyboardInterrupt):
            return True
        seen.add(id(link))
        link = link.__context__
    return False
