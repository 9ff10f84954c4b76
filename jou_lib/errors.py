"""The one exception base class of jou_lib.

Every user error (a missing file, a malformed row, too few groups …) is raised as a
:class:`JouError` that knows *where* it happened and *what* went wrong, so the command line
can print exactly one line ``jou: error: <where>: <what>`` and exit 1.
"""

from __future__ import annotations

__all__ = ["JouError"]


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
        self.where = str(where)
        self.what = " ".join(str(what).split())  # one line, always
        super().__init__(f"{self.where}: {self.what}")

    def __reduce__(self):  # picklable: errors of worker processes reach the caller (jou extract --jobs)
        return (type(self), (self.where, self.what))
