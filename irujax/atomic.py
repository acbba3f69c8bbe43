"""Atomic outputs: nothing partial or corrupt is ever left where a user looks.

Files are written to a temporary sibling and renamed into place (``os.replace`` is atomic on
POSIX within one filesystem). Output directories are built in a hidden temporary sibling and
renamed into place when complete; an existing output is replaced only when ``force`` is set,
and then only after the new one is complete. An exception or a signal (SIGINT, SIGTERM) while
building removes the temporary directory and leaves the old output, if any, untouched.
"""

import contextlib
import json
import os
import shutil
import signal
import tempfile
import threading
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from irujax.errors import OutputExistsError


def write_bytes(path: str | Path, data: bytes) -> Path:
    """Writes ``data`` to ``path`` atomically (temporary file in the same folder, then rename)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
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


class _SignalsToExceptions:
    """Turns SIGTERM into KeyboardInterrupt while active (main thread only), so that cleanup
    in ``finally`` blocks runs for both SIGINT and SIGTERM."""

    def __enter__(self):
        self._old = None
        if threading.current_thread() is threading.main_thread():
            self._old = signal.getsignal(signal.SIGTERM)

            def _raise(signum, frame):
                raise KeyboardInterrupt(f"signal {signum}")

            signal.signal(signal.SIGTERM, _raise)
        return self

    def __exit__(self, *exc):
        if self._old is not None:
            signal.signal(signal.SIGTERM, self._old)
        return False


@contextlib.contextmanager
def output_directory(path: str | Path, *, force: bool = False) -> Iterator[Path]:
    """Builds an output directory atomically.

    Yields a temporary directory next to ``path``; write everything there. On normal exit it
    is renamed to ``path`` (an existing ``path`` is replaced only with ``force=True``). On an
    exception, SIGINT or SIGTERM the temporary directory is removed and ``path`` is untouched.

    Raises:
      OutputExistsError: ``path`` exists, is not empty and ``force`` is False (raised before
        anything is written).
    """
    path = Path(path).absolute()
    if path.exists() and not force:
        if not path.is_dir() or any(path.iterdir()):
            raise OutputExistsError(
                "exists; pass --force to replace it", path=path, field="--out"
            )
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".partial", dir=path.parent))
    try:
        with _SignalsToExceptions():
            yield tmp
            if path.exists():
                old = Path(tempfile.mkdtemp(prefix=f".{path.name}.", suffix=".old", dir=path.parent))
                os.rmdir(old)
                os.replace(path, old)
                os.replace(tmp, path)
                shutil.rmtree(old, ignore_errors=True)
            else:
                os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
