"""The one exception base class of jou_lib.

Every user error (a missing file, a malformed row, too few groups …) is raised as a
:class:`JouError` that knows *where* it happened and *what* went wrong, so the command line
can print exactly one line ``jou: error: <where>: <what>`` and exit 1.
"""

from __future__ import annotations

__all__ = ["JouError"]

#: Every character :meth:`str.splitlines` breaks at, shown escaped (``\\n``) in a place.
_LINE_BREAKS = {ord(c): repr(c)[1:-1] for c in "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"}


class JouError(Exception):
    """A user-facing error bound to a place (a file, ``FILE:LINE``, a CSV row, a topic).

    Parameters
    ----------
    where : str
        The place: a path, ``path:line``, ``path: row 3``, ``bag.bag: /topic`` ….
    what : str
        What is wrong there, one line.
    """

    def __init__(self, where: str, what: str) -> None:
        self.where = str(where).translate(_LINE_BREAKS)  # one line, always: a newline in a path shows as \n
        self.what = " ".join(str(what).split())
        super().__init__(f"{self.where}: {self.what}")

    def __reduce__(self):  # picklable: errors of worker processes reach the caller (jou extract --jobs)
        return (type(self), (self.where, self.what))
