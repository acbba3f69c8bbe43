"""Atomic outputs: nothing partial or corrupt is ever left where a user looks.

Files are written to a temporary sibling and renamed into place (``os.replace`` is atomic on
POSIX within one filesystem). Output directories are built in a hidden temporary sibling and
renamed into place when complete; an existing output is replaced only when ``force`` is set,
and then only after the new one is complete. An exception or a signal (SIGINT, SIGTERM) while
building removes the temporary directory and leaves the old output, if any, untouched.

What a command may replace (``irujax`` commands pass ``marker=True``):

- Every output directory they build holds the marker file ``MARKER`` (``.irujax-output``).
  ``--force`` replaces an existing directory only when it holds that marker, i.e. when irujax
  wrote it; a non-empty directory without it (a user's folder, an older irujax's output) is
  refused, ``--force`` or not. An empty directory is simply used.
- ``check_outside_inputs`` refuses an output that is, contains or (for whole datasets) lies
  inside what the run reads, before anything is read or written.
- ``check_writable`` finds an output that cannot be written before the work starts.
"""

import contextlib
import gc
import json
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterable, Iterator
from pathlib import Path
from typing import Any

from irujax.errors import IrujaxError, OutputExistsError


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Writes ``data`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            os.fchmod(f.fileno(), 0o666 & ~_umask())  # mkstemp makes 0600; open() would not
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        with contextlib.suppress(FileNotFoundError):
            os.unlink(tmp)
        raise
    return path


def write_text(path: str | Path, text: str) -> Path:
    """Writes UTF-8 ``text`` to ``path`` atomically."""
    return write_bytes(path, text.encode("utf-8"))


def write_json(path: str | Path, obj: Any, *, indent: int | None = 2) -> Path:
    """Writes ``obj`` as JSON (sorted keys are *not* imposed; insertion order is kept)."""
    return write_text(path, json.dumps(obj, indent=indent, allow_nan=False) + "\n")


class Interrupted(KeyboardInterrupt):
    """SIGINT or SIGTERM arrived while an ``interrupt_guard`` was active.

    A ``KeyboardInterrupt`` (so existing handlers treat both signals alike) that knows its
    signal; the CLI exits ``128 + signum`` (130 for SIGINT, 143 for SIGTERM).
    """

    def __init__(self, signum: int):
        super().__init__(f"signal {signum}")
        self.signum = int(signum)


_GUARDED = (signal.SIGINT, signal.SIGTERM)
_guard_depth = 0
_defer_depth = 0
_caught: list[int] = []
_old_handlers: dict[int, Any] = {}


def _unraisable_context(frame) -> bool:
    """Whether ``frame`` runs inside a garbage-collector callback or a ``__del__``, where
    CPython prints an exception as "ignored" (a traceback on stderr) and drops it."""
    codes = {getattr(cb, "__code__", None) for cb in gc.callbacks}
    for _ in range(64):
        if frame is None:
            return False
        if frame.f_code in codes or frame.f_code.co_name == "__del__":
            return True
        frame = frame.f_back
    return False


def _handler(signum, frame):
    _caught.append(signum)
    if _defer_depth == 0 and not _unraisable_context(frame):
        raise Interrupted(signum)
    # else: recorded; raise_if_interrupted raises it at the next safe point


def interrupted() -> int | None:
    """The first signal caught by the active guard, or None."""
    return _caught[0] if _caught else None


def raise_if_interrupted() -> None:
    """Raises ``Interrupted`` if a signal arrived but its exception was lost.

    Python runs signal handlers between bytecodes, also inside garbage-collector callbacks
    (JAX registers one), where an exception would be printed as "ignored" and dropped; the
    handler then only records the signal, and this raises it at a safe point (per chunk,
    before a commit, when a command returns).
    """
    if _caught:
        raise Interrupted(_caught[0])


@contextlib.contextmanager
def interrupt_guard() -> Iterator[None]:
    """While active (re-entrant; main thread only, elsewhere a no-op), SIGINT and SIGTERM
    raise ``Interrupted`` and are remembered (``interrupted``, ``raise_if_interrupted``).

    A signal whose disposition is "ignore" when the outermost guard starts (``nohup``, a
    background job of a non-interactive shell) stays ignored.
    """
    global _guard_depth
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    if _guard_depth == 0:
        _caught.clear()
        _old_handlers.clear()
        for s in _GUARDED:
            old = signal.getsignal(s)
            if old is not signal.SIG_IGN:
                _old_handlers[s] = old
                signal.signal(s, _handler)
    _guard_depth += 1
    try:
        yield
    finally:
        _guard_depth -= 1
        if _guard_depth == 0:
            for s, old in _old_handlers.items():
                signal.signal(s, old if old is not None else signal.SIG_DFL)
            _old_handlers.clear()
            _caught.clear()


@contextlib.contextmanager
def _deferred_signals() -> Iterator[None]:
    """Signals arriving inside are recorded but raise nothing until the block is done, so a
    rename pair or a clean-up is never cut in half."""
    global _defer_depth
    _defer_depth += 1
    try:
        yield
    finally:
        _defer_depth -= 1


def _umask() -> int:
    try:
        with open("/proc/self/status", encoding="ascii") as f:
            for line in f:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def _missing_parents(path: Path) -> list[Path]:
    """The ancestors of ``path`` that do not exist yet, outermost first."""
    missing = []
    for p in path.parents:
        if os.path.lexists(p):
            break
        missing.append(p)
    return missing[::-1]


MARKER = ".irujax-output"
"""The file that marks a directory as written by irujax (``output_directory(marker=True)``)."""
_MARKER_TEXT = ("This directory was written by irujax. 'irujax ... --force' replaces only "
                "directories that hold this file.\n")


def is_irujax_output(path: str | Path) -> bool:
    """Whether the directory ``path`` holds irujax's output marker (``MARKER``)."""
    try:
        return os.path.isfile(os.path.join(path, MARKER))
    except (OSError, ValueError):
        return False


def _overlap(out: Path, other: Path) -> str | None:
    """How ``out`` overlaps ``other`` (both resolved): "is", "contains", "is inside" or None."""
    if out == other:
        return "is"
    if out in other.parents:
        return "contains"
    if other in out.parents:
        return "is inside"
    return None


def _resolved(p: str | Path) -> Path:
    return Path(os.path.realpath(Path(p).expanduser().absolute()))


def check_outside_inputs(out: str | Path, *, inputs: Iterable[str | Path] = (),
                         roots: Iterable[str | Path] = (), field: str = "--out") -> None:
    """Refuses an output path that would replace or delete what the run reads.

    ``out`` may not be or contain any of ``inputs`` (files or directories the command reads),
    nor be, contain or lie inside any of ``roots`` (whole datasets or earlier outputs: writing
    into them mixes results with data). Links are resolved first, so a link to an input is
    that input. This holds with ``--force`` too: it runs before anything is written.

    Raises:
      OutputExistsError: naming ``field`` and the input ``out`` overlaps.
    """
    o = _resolved(out)
    for root in roots:
        where = _overlap(o, _resolved(root))
        if where:
            raise OutputExistsError(f"{where} the input {root}; write outputs outside the input "
                                    "data", path=out, field=field)  # fmt: skip
    for p in inputs:
        where = _overlap(o, _resolved(p))
        if where in ("is", "contains"):
            raise OutputExistsError(f"{where} an input of the run ({p}); write outputs "
                                    "elsewhere", path=out, field=field)  # fmt: skip


def check_writable(path: str | Path, *, field: str = "--out") -> None:
    """Checks, before any work, that a file or directory can be created at ``path``.

    The nearest existing ancestor must be a directory in which a file can be created (tried
    for real with a temporary file that is removed again, so read-only file systems, missing
    permissions and ancestors that are files are all caught, also for root).

    Raises:
      IrujaxError: naming ``field`` with the system's reason.
    """
    p = Path(path).expanduser().absolute()
    parent = p.parent
    while not os.path.lexists(parent) and parent != parent.parent:
        parent = parent.parent
    if not os.path.isdir(parent):
        raise IrujaxError(f"cannot be created: {parent} is not a directory", path=path,
                          field=field)  # fmt: skip
    try:
        fd, tmp = tempfile.mkstemp(prefix=".irujax-probe.", dir=parent)
        os.close(fd)
        os.unlink(tmp)
    except OSError as e:
        raise IrujaxError(f"cannot be written ({e.strerror or e} in {parent})", path=path,
                          field=field) from None


def _check_replaceable(path: Path, *, force: bool, marker: bool) -> None:
    """The checks ``output_directory`` makes on an existing ``path`` before anything else."""
    if not os.path.lexists(path):
        return
    if not path.is_dir():
        raise OutputExistsError("exists and is not a directory; refusing to replace it",
                                path=path, field="--out")
    try:
        empty = not any(path.iterdir())
    except OSError as e:
        raise IrujaxError(f"cannot list the existing directory ({e.strerror or e})", path=path,
                          field="--out") from None
    if empty:
        return
    if marker and not is_irujax_output(path):
        raise OutputExistsError(
            f"exists and holds files irujax did not write (no {MARKER} marker); refusing to "
            "replace it, even with --force: remove it yourself or choose another --out",
            path=path, field="--out")  # fmt: skip
    if not force:
        raise OutputExistsError("exists; pass --force to replace it", path=path, field="--out")


def _commit(tmp: Path, path: Path) -> None:
    if os.path.lexists(path):
        old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
        os.rmdir(old)
        os.replace(path, old)
        try:
            os.replace(tmp, path)
        except BaseException:
            os.replace(old, path)
            raise
        shutil.rmtree(old, ignore_errors=True)
    else:
        os.replace(tmp, path)


@contextlib.contextmanager
def output_directory(path: str | Path, *, force: bool = False,
                     marker: bool = False) -> Iterator[Path]:  # fmt: skip
    """Builds an output directory atomically.

    Yields a temporary directory next to ``path``; write everything there. On normal exit it
    is renamed to ``path`` (an existing ``path`` is replaced only with ``force=True``). On an
    exception, SIGINT or SIGTERM the temporary directory is removed and ``path`` is untouched;
    so are the folders above ``path`` (those created for it are removed again). A signal
    that arrives while renaming or cleaning up is acted on once that is done. A symbolic link
    ``path`` is followed: the directory it leads to is replaced and the link kept. The
    directory gets the permissions of one made with ``mkdir`` (the umask decides).

    Args:
      path: the output directory.
      force: replace an existing, non-empty ``path``.
      marker: the directory gets the ``MARKER`` file (written first), and an existing
        non-empty ``path`` is replaced only when it holds one (``force`` or not: without the
        marker irujax did not write it). What every ``irujax`` command passes.

    Raises:
      OutputExistsError: ``path`` exists, is not empty and ``force`` is False, or it is not
        a directory (a file is never replaced by a directory, even with ``force``), or
        ``marker`` is set and it holds no marker; raised before anything is written.
      IrujaxError: the directory cannot be made or moved into place (permissions, ...).
      Interrupted: SIGINT or SIGTERM.
    """
    path = Path(os.path.realpath(Path(path).absolute()))
    _check_replaceable(path, force=force, marker=marker)
    with interrupt_guard():
        raise_if_interrupted()
        created = _missing_parents(path)
        tmp = None
        try:
            with _deferred_signals():
                try:
                    path.parent.mkdir(parents=True, exist_ok=True)
                    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial",
                                                dir=path.parent))
                    os.chmod(tmp, 0o777 & ~_umask())
                    if marker:
                        (tmp / MARKER).write_text(_MARKER_TEXT, encoding="ascii")
                except OSError as e:
                    raise IrujaxError(f"cannot create the output directory here "
                                      f"({e.strerror or e})", path=path, field="--out") from None
            raise_if_interrupted()
            yield tmp
            raise_if_interrupted()
            with _deferred_signals():
                try:
                    _commit(tmp, path)
                except OSError as e:
                    raise IrujaxError(f"cannot move the finished output into place "
                                      f"({e.strerror or e})", path=path, field="--out") from None
                created = []
            raise_if_interrupted()
        finally:
            with _deferred_signals():
                if tmp is not None and tmp.exists():
                    shutil.rmtree(tmp, ignore_errors=True)
                for p in reversed(created):
                    with contextlib.suppress(OSError):
                        p.rmdir()
