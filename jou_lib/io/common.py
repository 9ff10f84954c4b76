"""File I/O shared by every reader and writer of jou's files (the modules of :mod:`jou_lib.io.formats`,
the bag writer and export, the simulators).

**Outputs** are atomic: written to a temporary file beside the target, then renamed, so a failed or
interrupted run never leaves a half-written file or a temporary file behind, and a previous output
stays intact. Every failure of the operating system (a read-only or missing folder, a full disk, a
file-size limit, a name too long) is a :class:`JouError` naming the output; outputs get the user's
umask. :func:`check_output` is the shared validation of an output path, :func:`refuse_inputs` the
rule that an output never overwrites one of the inputs.

**Inputs** are read with errors that name the file: only regular files are read (a device such as
``/dev/zero`` or a FIFO is refused, not read forever); a UTF-8 byte-order mark is accepted.

**Interrupts**: :func:`interrupt` is the signal handler ``jou`` installs for SIGINT, SIGTERM and SIGHUP:
it raises :class:`Interrupted` (a :class:`KeyboardInterrupt`), so every ``finally`` removes its
temporary files; :func:`deferred_interrupts` holds a signal back while several renames publish one
output, so that output is either the old one or the complete new one.
"""

from __future__ import annotations

import contextlib
import csv
import io
import math
import os
import re
import shutil
import signal
import stat
import tempfile
import threading
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path

import yaml

from ..errors import JouError

__all__ = [
    "as_double",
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
    "require_regular_file",
    "read_text",
    "read_csv_rows",
    "csv_line",
    "read_yaml",
    "parse_bool",
    "parse_float",
    "parse_int",
    "yaml_number",
    "Interrupted",
    "interrupt",
    "deferred_interrupts",
    "raise_swallowed_interrupt",
    "pending_interrupt",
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


# --- interrupts ------------------------------------------------------------------------------


class Interrupted(KeyboardInterrupt):
    """Raised by :func:`interrupt` on SIGINT, SIGTERM or SIGHUP; ``signum`` is the signal."""

    def __init__(self, signum: int) -> None:
        self.signum = int(signum)
        super().__init__(signal.Signals(signum).name)


_DEFER = 0
_PENDING: list[int] = []
_TAKEN = False  # an interrupt was raised: later ones are ignored while the stack unwinds


def interrupt(signum: int, frame=None) -> None:
    """Signal handler: raise :class:`Interrupted` (held back inside :func:`deferred_interrupts`;
    only the first signal counts, so cleaning up is not interrupted itself)."""
    global _TAKEN
    if _TAKEN:
        return
    if not _PENDING:  # also when raised: an Interrupted that code swallows still ends the command
        _PENDING.append(signum)
    if _DEFER:
        return
    _TAKEN = True
    raise Interrupted(signum)


def raise_swallowed_interrupt() -> None:
    """Raise :class:`Interrupted` again if a signal was taken but the command goes on: the handler
    runs wherever the main thread is, and in a finaliser or a library's ``except BaseException`` its
    exception is lost. Called before an output is published, so such a run ends interrupted with
    nothing written, not with exit 0."""
    if _TAKEN and _PENDING and not _DEFER:
        raise Interrupted(_PENDING[0])


def reset_interrupts() -> None:
    """Forget earlier interrupts (``jou`` calls this when it installs :func:`interrupt`)."""
    global _TAKEN, _DEFER
    _TAKEN, _DEFER = False, 0
    _PENDING.clear()


def pending_interrupt() -> int | None:
    """A signal held back and not raised yet (its number), or None."""
    return _PENDING[0] if _PENDING else None


@contextlib.contextmanager
def deferred_interrupts() -> Iterator[None]:
    """Hold :func:`interrupt` back inside the block; a signal received there is raised when the
    block ends normally (and stays pending, :func:`pending_interrupt`, if it ends in an error)."""
    global _DEFER, _TAKEN
    _DEFER += 1
    try:
        yield
    finally:
        _DEFER -= 1
    if not _DEFER and _PENDING and not _TAKEN:
        signum = _PENDING[0]
        _TAKEN = True
        raise Interrupted(signum)


# --- inputs ----------------------------------------------------------------------------------


def require_regular_file(path: str | os.PathLike, *, folder_ok: bool = False, what: str = "file") -> Path:
    """``path`` if it is a regular file (or, with ``folder_ok``, a folder); a missing file, a
    folder, a device (``/dev/zero``), a FIFO or a socket is a :class:`JouError` naming it."""
    path = Path(path)
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise JouError(str(path), f"no such {what}") from None
    except OSError as err:
        raise JouError(str(path), f"cannot read: {os_reason(err)}") from err
    if stat.S_ISDIR(st.st_mode):
        if folder_ok:
            return path
        raise JouError(str(path), f"is a folder, not a {what}")
    if not stat.S_ISREG(st.st_mode):
        raise JouError(str(path), "not a regular file (a device, FIFO or socket): refused" + ("" if what == "file" else f" as a {what}"))
    return path


def read_text(path: str | os.PathLike, what: str = "file") -> str:
    """The text of a regular file (UTF-8, a byte-order mark dropped); a missing, unreadable or
    non-regular file is a :class:`JouError` naming it."""
    path = require_regular_file(path, what=what)
    try:
        data = path.read_bytes()
    except OSError as err:
        raise JouError(str(path), f"cannot read: {os_reason(err)}") from err
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as err:
        raise JouError(str(path), f"cannot read: not UTF-8 text (byte {err.start})") from None


def read_csv_rows(path: str | os.PathLike, required: Sequence[str], kind: str) -> csv.DictReader:
    """A CSV file's rows after checking the header has ``required`` and no column twice.

    ``#`` lines are comments only before the header (a data row may start with ``#``: a
    trajectory title); blank lines are skipped; quoted fields may hold commas, quotes and
    newlines (the :mod:`csv` rules). ``kind`` names the expected file in the errors
    (``'STATS.csv'``, ``'LEGS.csv'``).
    """
    text = read_text(path)
    pos = 0
    while pos < len(text):  # leading comment and blank lines
        end = text.find("\n", pos)
        end = len(text) if end < 0 else end + 1
        line = text[pos:end]
        if line.strip() and not line.lstrip().startswith("#"):
            break
        pos = end
    body = text[pos:]
    if not body.strip():
        raise JouError(str(path), f"empty file, expected a {kind} header")
    reader = csv.DictReader(io.StringIO(body, newline=""))
    try:
        names = reader.fieldnames or []
    except csv.Error as err:
        raise JouError(f"{path}: header", f"cannot read: {err}") from None
    dup = sorted({c for c in names if names.count(c) > 1})
    if dup:
        raise JouError(f"{path}: header", f"column(s) given twice: {', '.join(dup)}")
    missing = [c for c in required if c not in names]
    if missing:
        raise JouError(f"{path}: header", f"missing column(s) {', '.join(missing)}")
    return reader


def csv_line(fields: Iterable) -> str:
    """One CSV row as :class:`csv.writer` writes it (minimal quoting, ``\n`` ends the line), but a
    field with a carriage return is quoted too (the csv module leaves a lone ``\r`` bare when the
    line terminator is ``\n``, and its reader then breaks the row there)."""
    out = []
    for f in fields:
        f = str(f)
        if any(c in f for c in ',"\n\r'):
            f = '"' + f.replace('"', '""') + '"'
        out.append(f)
    return ",".join(out) + "\n"


# --- numbers ---------------------------------------------------------------------------------


def parse_float(text: str) -> float:
    """A number of a table field: as :func:`float`, but digit separators (``1_0``) are refused."""
    if "_" in text:
        raise ValueError(f"not a number: {text!r} (no '_' in numbers)")
    return float(text)


def parse_int(text: str) -> int:
    """An integer of a table field: as :func:`int`, but digit separators (``1_0``) are refused."""
    if "_" in text:
        raise ValueError(f"not an integer: {text!r} (no '_' in numbers)")
    return int(text)


def as_double(value: int | float, where: str) -> float:
    """``float(value)``, and an integer beyond the largest double (about 1.8e308: ``10**400``) a
    :class:`JouError` naming ``where`` instead of an OverflowError (a YAML integer has no bound)."""
    try:
        return float(value)
    except OverflowError:
        k = math.floor(math.log10(abs(int(value))))
        raise JouError(where, f"too large for a double: an integer of about {'-' if value < 0 else ''}10^{k} "
                              "(the largest double is about 1.8e308)") from None  # fmt: skip


def yaml_number(value, where: str, finite: bool = True) -> float:
    """A YAML value that must be a number: an int or a float, never a bool (``true`` is not 1)
    or a string (a quoted ``"0.5"``, ``1_0``); non-finite values are refused unless ``finite`` is
    False."""
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise JouError(where, f"expected a number, got {value!r}")
    x = as_double(value, where)
    if finite and not math.isfinite(x):
        raise JouError(where, f"value is not finite ({value!r})")
    return x


# --- YAML ------------------------------------------------------------------------------------

_INT = "tag:yaml.org,2002:int"
_FLOAT = "tag:yaml.org,2002:float"


class _StrictLoader(yaml.SafeLoader):
    """The safe loader with YAML 1.2 numbers (``1_0``, ``1:30``, ``010`` octal are not numbers
    of YAML 1.2; ``1e-3`` is one) and mappings that refuse a key given twice."""

    def construct_mapping(self, node, deep=False):
        if isinstance(node, yaml.MappingNode):
            seen: dict = {}
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    continue
                key = self.construct_object(key_node, deep=True)
                try:
                    hash(key)
                except TypeError:  # an unhashable key: the base class says so
                    continue
                if key in seen:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"key {key!r} given twice (first on line {seen[key]})", key_node.start_mark
                    )
                seen[key] = key_node.start_mark.line + 1
        return super().construct_mapping(node, deep=deep)

    def construct_yaml_int(self, node):
        value = str(self.construct_scalar(node))
        if "_" in value or ":" in value:
            raise yaml.constructor.ConstructorError(None, None, f"not an integer: {value!r}", node.start_mark)
        text = value.lower().lstrip("+")
        neg = text.startswith("-")
        text = text.lstrip("-")
        base = 16 if text.startswith("0x") else 8 if text.startswith("0o") else 2 if text.startswith("0b") else 10
        digits = text[2:] if base != 10 else text
        try:
            n = int(digits, base)
        except ValueError:
            raise yaml.constructor.ConstructorError(None, None, f"not an integer: {value!r}", node.start_mark) from None
        return -n if neg else n

    def construct_yaml_float(self, node):
        value = str(self.construct_scalar(node))
        low = value.lower()
        if low in (".inf", "+.inf"):
            return math.inf
        if low == "-.inf":
            return -math.inf
        if low == ".nan":
            return math.nan
        if "_" in value or ":" in value:
            raise yaml.constructor.ConstructorError(None, None, f"not a number: {value!r}", node.start_mark)
        try:
            return float(value)
        except ValueError:
            raise yaml.constructor.ConstructorError(None, None, f"not a number: {value!r}", node.start_mark) from None


_StrictLoader.yaml_implicit_resolvers = {
    k: [(tag, rx) for tag, rx in v if tag not in (_INT, _FLOAT)] for k, v in yaml.SafeLoader.yaml_implicit_resolvers.items()
}
_StrictLoader.add_implicit_resolver(_INT, re.compile(r"^(?:[-+]?[0-9]+|0x[0-9a-fA-F]+|0o[0-7]+)$"), list("-+0123456789"))
_StrictLoader.add_implicit_resolver(
    _FLOAT,
    re.compile(r"^(?:[-+]?(?:\.[0-9]+|[0-9]+(?:\.[0-9]*)?)(?:[eE][-+]?[0-9]+)?|[-+]?\.(?:inf|Inf|INF)|\.(?:nan|NaN|NAN))$"),
    list("-+.0123456789"),
)
_StrictLoader.add_constructor(_INT, _StrictLoader.construct_yaml_int)
_StrictLoader.add_constructor(_FLOAT, _StrictLoader.construct_yaml_float)


#: Bounds of the YAML files jou reads (setups, models, parameters: a few kB and a few hundred
#: values each). Beyond them a file is refused with the bound named: a 1 kB "billion laughs" alias
#: bomb expands to 10⁹ values, and nesting 100 000 deep exhausts the parser's recursion.
MAX_YAML_BYTES = 1 << 20  # 1 MiB
MAX_YAML_DEPTH = 64  # nested mappings and sequences
MAX_YAML_VALUES = 100_000  # nodes, every alias counted as the whole value it repeats


def _yaml_depth_and_values(text: str, where: str) -> None:
    """Refuse, before anything is built, YAML nested deeper than :data:`MAX_YAML_DEPTH` (the event
    stream is read iteratively: no recursion) or expanding, aliases included, to more than
    :data:`MAX_YAML_VALUES` nodes (each anchored value's size is counted once and added at every
    alias, so the count costs no more than the file)."""
    depth, sizes, stack = 0, {}, [[0, None]]  # per open collection: [nodes so far, its anchor]
    for event in yaml.parse(text, Loader=_StrictLoader):
        if isinstance(event, (yaml.SequenceStartEvent, yaml.MappingStartEvent)):
            depth += 1
            if depth > MAX_YAML_DEPTH:
                raise JouError(where, f"YAML nested deeper than {MAX_YAML_DEPTH} levels: refused (MAX_YAML_DEPTH)")
            stack.append([1, event.anchor])
        elif isinstance(event, (yaml.SequenceEndEvent, yaml.MappingEndEvent)):
            depth -= 1
            n, anchor = stack.pop()
            stack[-1][0] += n
            if anchor is not None:
                sizes[anchor] = n
        elif isinstance(event, (yaml.ScalarEvent, yaml.AliasEvent)):
            n = 1 if isinstance(event, yaml.ScalarEvent) else sizes.get(event.anchor, 1)
            if isinstance(event, yaml.ScalarEvent) and event.anchor is not None:
                sizes[event.anchor] = 1
            stack[-1][0] += n
        if sum(level[0] for level in stack) > MAX_YAML_VALUES:  # at most MAX_YAML_DEPTH + 1 terms
            raise JouError(where, f"YAML expands to more than {MAX_YAML_VALUES} values (aliases repeat whole values): "
                                  "refused (MAX_YAML_VALUES)")  # fmt: skip


def read_yaml(path: str | os.PathLike):
    """A YAML document (safe loader, YAML 1.2 numbers, a key given twice refused); a missing file
    or bad YAML is a :class:`JouError` naming the file and, where known, the line. Files beyond
    :data:`MAX_YAML_BYTES`, :data:`MAX_YAML_DEPTH` or :data:`MAX_YAML_VALUES` are refused."""
    size = require_regular_file(path).stat().st_size
    if size > MAX_YAML_BYTES:
        raise JouError(str(path), f"{size} bytes: larger than jou's YAML files can be ({MAX_YAML_BYTES} bytes, MAX_YAML_BYTES)")
    text = read_text(path)
    try:
        _yaml_depth_and_values(text, str(path))
        return yaml.load(text, Loader=_StrictLoader)  # noqa: S506 - a SafeLoader subclass
    except yaml.YAMLError as err:
        mark = getattr(err, "problem_mark", None)
        where = f"{path}:{mark.line + 1}" if mark is not None else str(path)
        problem = getattr(err, "problem", None)
        msg = problem or (str(err).splitlines()[0] if str(err) else type(err).__name__)
        raise JouError(where, f"cannot read YAML: {msg}") from None


def parse_bool(text: str) -> bool:
    """``true``/``false`` (also 1/0, yes/no, any case) of a table's ``imu_ok`` field."""
    t = text.strip().lower()
    if t in ("true", "1", "yes"):
        return True
    if t in ("false", "0", "no"):
        return False
    raise ValueError(f"imu_ok must be true or false, got {text!r}")
