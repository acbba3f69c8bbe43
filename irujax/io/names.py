"""Names taken from input data that become file or folder names.

Sequence ids, frame ids and intersection names come from a user's ``data_info.json``; some of
them name what irujax writes (``OUT/<intersection>_<sequence>/`` when ``irujax map`` maps
several sequences, ``irujax map-many``'s task folders). Such a name must be one harmless path
component: ``Path(out) / name`` has to stay directly inside ``out``.

- ``component_problem(name)`` says why a name is not one safe component (empty, ``.``/``..``,
  a ``/`` or ``\\`` separator, hence no absolute path, a NUL or other control character, or
  longer than ``MAX_NAME_CHARS``), or None. The dataset reader refuses frame and sequence ids
  with a problem, as it refuses a path that leaves the dataset root.
- ``safe_component(name)`` maps any name to a portable folder name (letters, digits, ``_ . -``;
  not hidden, at most ``MAX_NAME_CHARS``). A name it had to change gets a short hash of the
  original, so that two different names never map to one folder; the original stays in the
  output's ``summary.json``.

>>> component_problem("0007") is None, component_problem("../../x")
(True, "holds a path separator ('/' or '\\\\')")
>>> safe_component("yizhuang06_0007"), safe_component("/var/data/victim")
('yizhuang06_0007', '_var_data_victim-db958eab')
"""

import hashlib
import re

MAX_NAME_CHARS = 128
"""Longest id or name used in a file or folder name (file systems allow 255 bytes)."""

_PORTABLE = re.compile(r"[A-Za-z0-9_.\-]+")


def component_problem(name: str) -> str | None:
    """Why ``name`` cannot be used as one path component, or None when it can."""
    if not name:
        return "is empty"
    if "\x00" in name:
        return "holds a NUL character"
    if "/" in name or "\\" in name:
        return "holds a path separator ('/' or '\\')"
    if name in (".", ".."):
        return f"is {name!r}, a reference to a directory"
    if not name.isprintable():
        return "holds control characters"
    if len(name) > MAX_NAME_CHARS:
        return f"is {len(name)} characters long (at most {MAX_NAME_CHARS})"
    return None


def safe_component(name: str, *, fallback: str = "sequence") -> str:
    """A portable folder name for ``name``: itself when it is one already (module docstring).

    Characters other than ASCII letters, digits, ``_``, ``.`` and ``-`` become ``_``; a name
    starting with ``.`` or ``-`` gets a leading ``_``; an overlong one is cut. A changed name
    ends in ``-`` and 8 hex digits of the SHA-256 of the original, so distinct names stay
    distinct. ``fallback`` names an empty ``name``.
    """
    if not name:
        return fallback
    if _PORTABLE.fullmatch(name) and name[0] not in ".-" and len(name) <= MAX_NAME_CHARS:
        return name
    tag = hashlib.sha256(name.encode("utf-8", "surrogatepass")).hexdigest()[:8]
    body = re.sub(r"[^A-Za-z0-9_.\-]", "_", name)
    if body[0] in ".-":
        body = "_" + body
    return f"{body[:MAX_NAME_CHARS - 9]}-{tag}"


def sequence_dirname(seq) -> str:
    """``<intersection>_<sequence>`` of a sequence, made a portable folder name
    (``safe_component``): the output folder of its map under ``--out``.

    The names come from the user's data_info.json: ``/var/data/victim`` or ``../../x`` must
    name a folder inside ``--out``, not a path elsewhere.
    """
    return safe_component("_".join(p for p in (seq.intersection, seq.sequence_id) if p))
