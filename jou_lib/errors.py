"""The one exception base class of jou_lib.

Every user error (a missing file, a malformed row, too few groups …) is raised as a
:class:`JouError` that knows *where* it happened and *what* went wrong, so the command line
can print exactly one line ``jou: error: <where>: <what>`` and exit 1.
"""

from __future__ import annotations

__all__ = ["JouError"]

#: Every character :meth:`str.splitlines` breaks at, shown escaped (``\\n``) in a place.
_LINE_BREAKS = {ord(c): repr(c)[1:-1] for c in "\n\r\x0b\x0c\x1c\x1d\x1e\x85\u2028\u2029"}

#: An error is one line a person reads: a value shown in it (a YAML value, a row) is cut beyond this.
MAX_MESSAGE_CHARS = 2000


def _one_line(text: str, breaks: bool) -> str:
    """``text`` as one line (line breaks escaped, or runs of white space as one space), cut after
    :data:`MAX_MESSAGE_CHARS` characters (a huge value would otherwise fill a terminal)."""
    head = text[: 4 * MAX_MESSAGE_CHARS]  # only what can be shown is cleaned
    line = head.translate(_LINE_BREAKS) if breaks else " ".join(head.split())
    if len(line) <= MAX_MESSAGE_CHARS and len(head) == len(text):
        return line
    return f"{line[:MAX_MESSAGE_CHARS]} … (cut: {len(text)} characters in all)"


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
        self.where = _one_line(str(where), breaks=True)  # one line, always: a newline in a path shows as \n
        self.what = _one_line(str(what), breaks=False)
        super().__init__(f"{self.where}: {self.what}")

    def __reduce__(self):  # picklable: errors of worker processes reach the caller (jou extract --jobs)
        return (_rebuild, (type(self), self.where, self.what))


def _rebuild(cls: type[JouError], where: str, what: str) -> JouError:
    """A pickled error as it was: its place and message already one line (and cut), not cut again."""
    err = cls.__new__(cls)
    Exception.__init__(err, f"{where}: {what}")
    err.where, err.what = where, what
    return err
