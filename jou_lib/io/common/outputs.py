"""Outputs: the shared validation of an output path (:func:`check_output`), the rule that an output
never overwrites an input (:func:`refuse_inputs`), folders created and removed again on a failure, and
atomic writes — one file (:func:`atomic_write`) or several together through a temporary folder
(:func:`atomic_files`, :func:`staged_folder`) — with the user's umask.
"""

from __future__ import annotations

import contextlib
import os
import shutil
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

from ...errors import JouError
from .interrupts import deferred_interrupts, raise_swallowed_interrupt

__all__ = [
    "atomic_write",
    "check_output",
    "refuse_inputs",
    "ensure_folder",
    "created_folder",
    "missing_folders",
    "remove_empty_folders",
    "make_temporary_folder",
    "temporary_folder",
    "publish_folder",
    "atomic_files",
    "staged_folder",
    "relocated",
    "user_umask",
    "os_reason",
]


#: The longest file name (bytes) when the file system does not say (POSIX ``NAME_MAX``).
NAME_MAX = 255
#: Bytes ``tempfile`` adds to a temporary file's prefix: 8 random characters and ``.tmp``.
_TMP_EXTRA = 8 + len(".tmp")


# --- the operating system --------------------------------------------------------------------


def os_reason(err: OSError) -> str:
    """The operating system's words for an error (``'No space left on device'``), one line."""
    return err.strerror or str(err) or type(err).__name__


_UMASK_LOCK = threading.Lock()


def user_umask() -> int:
    """The process's umask, read without changing it (``/proc/self/status``; elsewhere set and
    restored under a lock)."""
    with contextlib.suppress(OSError, ValueError):
        with open("/proc/self/status", encoding="ascii", errors="replace") as fh:
            for line in fh:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    with _UMASK_LOCK:
        old = os.umask(0o022)
        os.umask(old)
    return old


def _name_max(folder: Path) -> int:
    try:
        return int(os.pathconf(folder, "PC_NAME_MAX"))
    except (OSError, ValueError):
        return NAME_MAX


def _tmp_prefix(name: str, limit: int = NAME_MAX) -> str:
    """``.<name>.``, the name cut so that the temporary name stays within ``limit`` bytes."""
    room = limit - _TMP_EXTRA - 2
    raw = os.fsencode(name)
    if len(raw) > room:
        name = raw[:room].decode("utf-8", errors="ignore")
    return f".{name}."


def _is_folder_syntax(given: str) -> bool:
    return given.endswith(os.sep) or (os.altsep is not None and given.endswith(os.altsep)) or Path(given).name in ("", ".", "..")


def check_output(path: str | os.PathLike, *, folder: bool = False) -> Path:
    """Check an output path before any work is done; returns it as a :class:`~pathlib.Path`.

    A file output must not be empty, end in ``/`` or name an existing folder or a device (a
    rename would replace the device node); its name must fit the file system (255 bytes). A
    folder output must not be an existing file. The nearest existing ancestor must be a folder.

    Raises
    ------
    JouError
        ``where`` is the path as given.
    """
    given = os.fspath(path)
    if isinstance(given, bytes):
        given = os.fsdecode(given)
    if given == "":
        raise JouError("output", "an empty path is not a file or folder name")
    where = given
    p = Path(given)
    if not folder and _is_folder_syntax(given):
        raise JouError(where, "names a folder (ends in '/'); give a file name")
    parent = p.parent
    while True:  # the nearest existing ancestor must be a folder
        try:
            pst = os.stat(parent)
        except (FileNotFoundError, NotADirectoryError):
            if parent == parent.parent:
                break
            parent = parent.parent
            continue
        except OSError as err:
            raise JouError(where, f"cannot use the folder {parent}: {os_reason(err)}") from err
        if not stat.S_ISDIR(pst.st_mode):
            raise JouError(where, f"cannot create a folder under {parent}: it is a file, not a folder")
        break
    limit = _name_max(parent)
    for part in p.parts:
        if len(os.fsencode(part)) > limit:
            raise JouError(where, f"the name is longer than the file system allows ({len(os.fsencode(part))} bytes > {limit})")
    try:
        st = os.stat(p)
    except (FileNotFoundError, NotADirectoryError):
        st = None
    except OSError as err:
        raise JouError(where, f"cannot use as output: {os_reason(err)}") from err
    if st is not None:
        if folder and not stat.S_ISDIR(st.st_mode):
            raise JouError(where, "exists and is not a folder")
        if not folder and stat.S_ISDIR(st.st_mode):
            raise JouError(where, "is a folder; give a file name")
        if not folder and not stat.S_ISREG(st.st_mode):
            raise JouError(where, "exists and is not a regular file (a device, FIFO or socket): refused")
    return p


def _same_file(a: Path, b: Path) -> bool:
    try:
        return os.path.samefile(a, b)
    except OSError:
        return os.path.abspath(a) == os.path.abspath(b)


def refuse_inputs(outputs: Iterable[str | os.PathLike], inputs: Iterable[str | os.PathLike | None]) -> None:
    """Raise a :class:`JouError` if an output is one of the inputs (the same path or file: a
    symbolic or hard link counts), or lies inside an input folder (a ROS2 bag)."""
    ins = [Path(i) for i in inputs if i is not None and os.fspath(i) != ""]
    for out in outputs:
        o = Path(out)
        for i in ins:
            inside = i.is_dir() and os.path.abspath(o).startswith(os.path.join(os.path.abspath(i), ""))
            if _same_file(o, i) or inside:
                raise JouError(os.fspath(out), f"is also an input ({os.fspath(i)}); write the output elsewhere")


def ensure_folder(folder: str | os.PathLike, where: str | None = None) -> Path:
    """Create a folder and its parents (umask permissions); an operating-system error is a
    :class:`JouError` (``where``: the output it is for, default the folder)."""
    folder = Path(folder)
    where = os.fspath(folder) if where is None else where
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except FileExistsError as err:
        raise JouError(where, f"cannot create the folder {folder}: a file of that name exists") from err
    except OSError as err:
        raise JouError(where, f"cannot create the folder {folder}: {os_reason(err)}") from err
    return folder


def missing_folders(folder: str | os.PathLike) -> list[Path]:
    """The folders of ``folder`` and its ancestors that do not exist yet, deepest first (what
    :func:`ensure_folder` will create, so that a failure can remove them again)."""
    out = []
    p = Path(os.path.abspath(folder))
    while not os.path.lexists(p) and p != p.parent:
        out.append(p)
        p = p.parent
    return out


def remove_empty_folders(folders: Iterable[Path]) -> None:
    """Remove the folders (deepest first) that are still empty: those a failed run created."""
    for d in folders:
        with contextlib.suppress(OSError):
            d.rmdir()


@contextlib.contextmanager
def created_folder(folder: str | os.PathLike, where: str | None = None) -> Iterator[Path]:
    """:func:`ensure_folder` for the ``with`` block; on a failure inside it (an interrupt
    included) the folders it created are removed again if they are empty."""
    made = missing_folders(folder)
    try:
        yield ensure_folder(folder, where)
    except BaseException:
        remove_empty_folders(made)
        raise


@contextlib.contextmanager
def atomic_write(path: str | os.PathLike, mode: str = "w", **kwargs) -> Iterator:
    """Open a temporary file next to ``path``; on success give it the umask's permissions and
    rename it onto ``path``.

    The path is checked first (:func:`check_output`) and its folder created. On any exception
    inside the ``with`` block (an interrupt included) the temporary file is removed and ``path``
    is left untouched (absent if it did not exist). An operating-system error (a full disk, a
    file-size limit, a read-only folder) is raised as a :class:`JouError` naming ``path``.
    """
    given = os.fspath(path)
    path = check_output(path)
    with created_folder(path.parent, given):
        tmp: str | None = None
        try:
            with deferred_interrupts():  # a signal is taken once the name is known, so it is removed
                fd, tmp = tempfile.mkstemp(prefix=_tmp_prefix(path.name, _name_max(path.parent)), suffix=".tmp", dir=path.parent)
            with os.fdopen(fd, mode, **kwargs) as fh:
                yield fh
            raise_swallowed_interrupt()
            os.chmod(tmp, 0o666 & ~user_umask())
            os.replace(tmp, path)
        except BaseException as exc:
            if tmp is not None:
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(tmp)
            if isinstance(exc, OSError):
                raise JouError(given, f"cannot write: {os_reason(exc)}") from exc
            raise


def make_temporary_folder(target: str | os.PathLike, where: str | None = None) -> Path:
    """Create a new temporary folder beside ``target`` (``.<name>.XXXXXXXX.tmp``, its parents
    created); an operating-system error is a :class:`JouError` (``where``: default ``target``).

    Call it inside a ``try`` whose handler removes the folder, and inside
    :func:`deferred_interrupts` assigned to a name that handler sees (or use
    :func:`temporary_folder`), so that an interrupt cannot leave it behind.
    """
    target = Path(target)
    where = os.fspath(target) if where is None else where
    ensure_folder(target.parent, where)
    try:
        return Path(tempfile.mkdtemp(prefix=_tmp_prefix(target.name, _name_max(target.parent)), suffix=".tmp", dir=target.parent))
    except OSError as err:
        raise JouError(where, f"cannot write: {os_reason(err)}") from err


@contextlib.contextmanager
def temporary_folder(target: str | os.PathLike, where: str | None = None) -> Iterator[Path]:
    """A new temporary folder beside ``target`` (:func:`make_temporary_folder`), removed with all
    it holds when the ``with`` block ends, unless it was renamed away (:func:`publish_folder`)."""
    tmp: Path | None = None
    made = missing_folders(Path(target).parent)
    try:
        with deferred_interrupts():
            tmp = make_temporary_folder(target, where)
        yield tmp
    except BaseException:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)
        remove_empty_folders(made)
        raise
    finally:
        if tmp is not None:
            shutil.rmtree(tmp, ignore_errors=True)


def publish_folder(tmp: Path, out: str | os.PathLike, names: Sequence[str]) -> None:
    """Move the finished files ``names`` of the temporary folder ``tmp`` into ``out``.

    An absent or empty ``out`` is replaced by ``tmp`` as a whole (given the umask's
    permissions); into an existing folder the files are renamed one by one (other files there
    stay) and ``tmp`` is removed. Interrupts wait until every rename is done.
    """
    out = Path(out)
    for n in names:
        if (out / n).is_dir():
            raise JouError(str(out / n), "is a folder; cannot replace it by a file")
    raise_swallowed_interrupt()
    try:
        with deferred_interrupts():
            if out.is_dir() and not any(out.iterdir()):
                with contextlib.suppress(OSError):
                    out.rmdir()  # an empty folder is replaced as a whole
            if not out.exists():
                os.chmod(tmp, 0o777 & ~user_umask())
                os.replace(tmp, out)
                return
            for n in names:
                os.replace(tmp / n, out / n)
    except OSError as err:
        raise JouError(str(out), f"cannot write: {os_reason(err)}") from err
    shutil.rmtree(tmp, ignore_errors=True)


@contextlib.contextmanager
def atomic_files(folder: str | os.PathLike, label: str = "out", where: str | None = None) -> Iterator[Path]:
    """Several output files written together: yield a temporary folder inside ``folder``
    (``.<label>.XXXXXXXX.tmp``); at the end of the ``with`` block every file written into it is
    renamed into ``folder`` (:func:`publish_folder`: an interrupt waits for the renames). A
    failure or an interrupt before that leaves every earlier file as it was, and no temporary one.
    ``where`` names the output in errors (default: ``folder``).
    """
    folder = Path(folder)
    with temporary_folder(folder / label, os.fspath(folder) if where is None else where) as tmp:
        try:
            yield tmp
        except JouError as err:
            raise relocated(err, tmp, folder) from err
        publish_folder(tmp, folder, sorted(p.name for p in tmp.iterdir()))


def relocated(err: JouError, tmp: Path, out: Path) -> JouError:
    """``err`` with a place inside the temporary folder ``tmp`` named as in ``out`` (where the file
    was going), so that no temporary name reaches the user."""
    if not err.where.startswith(str(tmp)):
        return err
    return JouError(str(out) + err.where[len(str(tmp)):], err.what)


def staged_folder(out_dir: str | os.PathLike, write):
    """Run ``write(tmp)`` on a new temporary folder beside ``out_dir``, then publish everything it
    wrote into ``out_dir`` (:func:`publish_folder`); a failure or an interrupt leaves ``out_dir`` as
    it was and no temporary folder. Returns what ``write`` returned, its paths (a Path, or the
    values of a dict or list) moved from the temporary folder to ``out_dir``."""
    out = check_output(out_dir, folder=True)
    with temporary_folder(out) as tmp:
        try:
            result = write(tmp)
        except JouError as err:
            raise relocated(err, tmp, out) from err
        publish_folder(tmp, out, sorted(p.name for p in tmp.iterdir()))

    def moved(v):
        if isinstance(v, Path) and v.is_relative_to(tmp):
            return out / v.relative_to(tmp)
        return v

    if isinstance(result, dict):
        return {k: moved(v) for k, v in result.items()}
    if isinstance(result, (list, tuple)):
        return type(result)(moved(v) for v in result)
    return moved(result)
