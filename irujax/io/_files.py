"""Reading a user's file whole, with one-line errors instead of ``OSError`` tracebacks.

Every reader in ``irujax.io`` reads its input through ``read_file_bytes``:

- a missing file is a ``MissingDataError``; a directory, a device, a FIFO or a socket (e.g. a
  link to ``/dev/zero``, which would be read forever) is a ``DataFormatError`` raised before
  any byte is read;
- a file larger than the reader's limit is refused before it is read (a mis-pointed path to a
  video or a disk image must not exhaust memory);
- any other ``OSError`` (permission denied, name too long, I/O error) is a one-line
  ``DataFormatError`` with the system's reason.
"""

import contextlib
import errno
import logging
import os
import stat
from collections.abc import Iterator
from pathlib import Path
from typing import BinaryIO

from irujax.errors import DataFormatError, MissingDataError

MiB = 1024 * 1024


def note(notes: list[str] | None, line: str, *, log: logging.Logger) -> None:
    """Appends a warning line to ``notes``; without a list to collect it, logs it as a warning.

    The readers' way of reporting what they repaired or tolerated: a caller that collects notes
    (the dataset reader puts them into ``Sequence.warnings``) passes a list, anyone else gets
    the line on ``log``.
    """
    if notes is None:
        log.warning(line)
    else:
        log.debug(line)
        notes.append(line)


def _reason(e: OSError) -> str:
    return e.strerror or errno.errorcode.get(e.errno or 0, "") or type(e).__name__


def check_regular_file(path: Path, *, field: str | None, what: str,
                       max_bytes: int | None = None) -> int:
    """The size of ``path`` in bytes after checking that it is a readable regular file.

    Raises:
      MissingDataError: no such file (or a dangling symbolic link).
      DataFormatError: a directory or other non-regular file, larger than ``max_bytes``, or
        ``stat`` failed for another reason.
    """
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise MissingDataError(f"{what} not found", path=path, field=field) from None
    except (OSError, ValueError) as e:  # ValueError: an embedded NUL byte
        reason = _reason(e) if isinstance(e, OSError) else str(e)
        if isinstance(e, OSError) and e.errno in (errno.ENOTDIR, errno.ELOOP):
            raise MissingDataError(f"{what} not found ({reason})", path=path,
                                   field=field) from None
        raise DataFormatError(f"cannot read the {what} ({reason})", path=path,
                              field=field) from None
    if stat.S_ISDIR(st.st_mode):
        raise DataFormatError(f"is a directory, not a {what}", path=path, field=field)
    if not stat.S_ISREG(st.st_mode):
        raise DataFormatError(f"not a regular file (a device, FIFO or socket), not a {what}",
                              path=path, field=field)
    if max_bytes is not None and st.st_size > max_bytes:
        raise DataFormatError(f"{st.st_size} bytes is more than any {what} should hold "
                              f"(limit {max_bytes // MiB} MiB)", path=path, field=field)
    return int(st.st_size)


@contextlib.contextmanager
def open_regular_file(path: str | Path, *, field: str | None, what: str,
                      max_bytes: int | None = None) -> Iterator[tuple[BinaryIO, int]]:
    """``(file, size)`` of the regular file ``path``, opened for reading in binary mode, for
    readers that read only part of a file (a header, then as much data as it announces).

    Raises:
      MissingDataError, DataFormatError: as ``check_regular_file`` (and a failing ``open``).
    """
    path = Path(path)
    size = check_regular_file(path, field=field, what=what, max_bytes=max_bytes)
    try:
        f = open(path, "rb")  # noqa: SIM115 - closed below
    except FileNotFoundError:  # removed between stat and open
        raise MissingDataError(f"{what} not found", path=path, field=field) from None
    except OSError as e:
        raise DataFormatError(f"cannot read the {what} ({_reason(e)})", path=path,
                              field=field) from None
    with f:
        yield f, size


def read_file_bytes(path: str | Path, *, field: str | None, what: str,
                    max_bytes: int | None = None) -> bytes:
    """The content of the regular file ``path`` (see ``check_regular_file`` for the errors)."""
    path = Path(path)
    check_regular_file(path, field=field, what=what, max_bytes=max_bytes)
    try:
        with open(path, "rb") as f:
            # not read(max_bytes + 1): that allocates the whole limit up front, for every file
            data = f.read()
    except FileNotFoundError:  # removed between stat and open
        raise MissingDataError(f"{what} not found", path=path, field=field) from None
    except OSError as e:
        raise DataFormatError(f"cannot read the {what} ({_reason(e)})", path=path,
                              field=field) from None
    if max_bytes is not None and len(data) > max_bytes:  # grew after stat
        raise DataFormatError(f"more than {max_bytes // MiB} MiB; more than any {what} should "
                              "hold", path=path, field=field)
    return data
