"""The one way the project reads YAML and JSON from files: bounded in size, depth and expansion.

``yaml.safe_load`` runs no code, but it still expands aliases (an 865-byte "billion laughs" document
of nested aliases becomes gigabytes of lists) and recurses once per nesting level (a document nested
50,000 deep ends in a RecursionError traceback); ``json.loads`` recurses the same way. The loaders
here refuse, with a :class:`UnsafeDocumentError` (a ValueError: one line and exit 2 at the CLI) that
names the file and the rule:

* a file larger than ``max_bytes`` (:data:`MAX_DOCUMENT_BYTES` by default), by its size on disk,
  before it is read;
* any YAML alias (``*name``; merge keys ``<<: *name`` included): the project's files never need one,
  and without aliases a document's size in memory is bounded by its size on disk;
* nesting deeper than :data:`MAX_DEPTH` levels (lists and mappings), in YAML while the document is
  composed (before any object is built) and in JSON before or while it is parsed.

YAML syntax errors stay ``yaml.YAMLError`` (the CLI names their line and column).
"""

from __future__ import annotations

import json
import math
import os
import re
from pathlib import Path
from typing import Any

#: the deepest nesting of lists and mappings a document may have (the project's files use < 10)
MAX_DEPTH = 100
#: the largest YAML or JSON file read (the project's configuration and run files are a few KiB)
MAX_DOCUMENT_BYTES = 8 << 20


class UnsafeDocumentError(ValueError):
    """A YAML or JSON document refused before it could take unbounded memory or recursion."""


def _read_text(path: str | os.PathLike, what: str, max_bytes: int) -> str:
    p = Path(path)
    size = p.stat().st_size  # FileNotFoundError etc. as they are: the CLI names the path
    if size > max_bytes:
        raise UnsafeDocumentError(f"{what} {str(p)!r} is {size} bytes, more than the allowed {max_bytes}; give a smaller file")
    with p.open("rb") as fh:
        data = fh.read(max_bytes + 1)  # the file may have grown since stat
    if len(data) > max_bytes:
        raise UnsafeDocumentError(f"{what} {str(p)!r} is more than the allowed {max_bytes} bytes; give a smaller file")
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise UnsafeDocumentError(f"{what} {str(p)!r} is not UTF-8 text (byte {exc.start}: {exc.reason}); save it as UTF-8") from None


# ---------------------------------------------------------------------------------------- YAML
def _loader_class():
    import yaml
    from yaml.composer import ComposerError
    from yaml.events import AliasEvent, MappingStartEvent, SequenceStartEvent

    class BoundedSafeLoader(yaml.SafeLoader):
        """yaml.SafeLoader (pure Python, so every node passes through ``compose_node``) without aliases
        and with a depth bound checked before the node is composed."""

        _depth = 0

        def compose_node(self, parent, index):
            if self.check_event(AliasEvent):
                event = self.peek_event()
                raise ComposerError(None, None, f"the alias *{event.anchor} is not allowed (aliases can expand a "
                                    "small file into gigabytes); write the value out", event.start_mark)
            nested = self.check_event(SequenceStartEvent, MappingStartEvent)
            if nested:
                self._depth += 1
                if self._depth > MAX_DEPTH:
                    event = self.peek_event()
                    raise ComposerError(None, None, f"the document nests deeper than {MAX_DEPTH} levels; flatten it",
                                        event.start_mark)
            try:
                return super().compose_node(parent, index)
            finally:
                if nested:
                    self._depth -= 1

    return BoundedSafeLoader


_LOADER = None


def yaml_loads(text: str, name: str = "<string>") -> Any:
    """The YAML document ``text`` as plain values (yaml.safe_load without aliases and deep nesting);
    ``name`` is the file the marks of errors name."""
    import yaml

    global _LOADER
    if _LOADER is None:
        _LOADER = _loader_class()
    loader = _LOADER(text)
    loader.name = name
    try:
        return loader.get_single_data()
    except RecursionError:  # a construct this module did not foresee: still one line
        raise UnsafeDocumentError(f"YAML {name!r} nests too deeply; flatten it") from None
    except yaml.composer.ComposerError as exc:
        if exc.problem and ("alias" in exc.problem or "nests deeper" in exc.problem):
            mark = exc.problem_mark
            where = f" line {mark.line + 1}, column {mark.column + 1}" if mark is not None else ""
            raise UnsafeDocumentError(f"YAML file {name!r}{where}: {exc.problem}") from None
        raise
    finally:
        loader.dispose()


def load_yaml(path: str | os.PathLike, what: str = "YAML file", max_bytes: int = MAX_DOCUMENT_BYTES) -> Any:
    """Read the YAML file ``path`` with the bounds of this module (``what`` names it in messages)."""
    return yaml_loads(_read_text(path, what, max_bytes), str(path))


# ---------------------------------------------------------------------------------------- JSON
_JSON_STRING = re.compile(r'"(?:[^"\\]|\\.)*"', re.S)


def _json_depth_ok(text: str) -> None:
    """UnsafeDocumentError when brackets outside strings nest deeper than MAX_DEPTH (strings removed by
    a regular expression, the depth a cumulative sum: no recursion); a malformed document passes here
    and fails in json.loads."""
    if text.count("[") + text.count("{") <= MAX_DEPTH:
        return
    import numpy as np

    b = np.frombuffer(_JSON_STRING.sub("", text).encode("utf-8", errors="replace"), dtype=np.uint8)
    step = np.zeros(b.size, dtype=np.int32)
    step[(b == ord("[")) | (b == ord("{"))] = 1
    step[(b == ord("]")) | (b == ord("}"))] = -1
    if b.size and int(np.cumsum(step, dtype=np.int32).max()) > MAX_DEPTH:
        raise UnsafeDocumentError(f"the JSON nests deeper than {MAX_DEPTH} levels; flatten it")


def _no_constant(name: str) -> Any:
    raise UnsafeDocumentError(f"the JSON holds the non-finite number {name}")


def json_loads(text: str | bytes, what: str = "JSON", allow_nan: bool = True) -> Any:
    """``json.loads`` with the depth bound; errors are ValueErrors naming ``what``. With ``allow_nan``
    False the constants NaN, Infinity and -Infinity (which json.dumps writes by default) are refused."""
    if isinstance(text, bytes):
        text = text.decode("utf-8", errors="replace")
    try:
        _json_depth_ok(text)
        return json.loads(text) if allow_nan else json.loads(text, parse_constant=_no_constant)
    except UnsafeDocumentError as exc:
        raise UnsafeDocumentError(f"{what}: {exc}") from None
    except RecursionError:
        raise UnsafeDocumentError(f"{what}: the JSON nests too deeply; flatten it") from None
    except json.JSONDecodeError as exc:
        raise ValueError(f"{what} is not JSON ({exc})") from None


def load_json(path: str | os.PathLike, what: str = "JSON file", max_bytes: int = MAX_DOCUMENT_BYTES,
              allow_nan: bool = True) -> Any:
    """Read the JSON file ``path`` with the bounds of this module."""
    return json_loads(_read_text(path, what, max_bytes), f"{what} {str(path)!r}", allow_nan)


# ---------------------------------------------------------------------------------------- zip archives
def check_zip(path: str | os.PathLike, what: str, max_total: int) -> dict[str, Any]:
    """The members (name -> ``zipfile.ZipInfo``) of the zip archive ``path`` (an SB3 model, an .npz)
    after checking, from the central directory alone (nothing is inflated), that no member and not all
    of them together inflate to more than ``max_total`` bytes nor more than the memory budget allows
    (:func:`enclose_env.util.budget.check_memory`). A member can never inflate beyond its declared
    size: ``zipfile`` stops there and fails its CRC check."""
    import zipfile

    from enclose_env.util.budget import check_memory

    p = Path(path)
    try:
        with zipfile.ZipFile(p) as zf:
            infos = zf.infolist()
    except zipfile.BadZipFile as exc:
        raise UnsafeDocumentError(f"{what} {str(p)!r} is not a zip archive ({exc})") from None
    total = 0
    for info in infos:
        total += info.file_size
        if info.file_size > max_total or total > max_total:
            raise UnsafeDocumentError(
                f"{what} {str(p)!r}: member {info.filename!r} inflates to {info.file_size} bytes ({total} so far), "
                f"more than the allowed {max_total}; give a file written by this project"
            )
    check_memory(f"reading {what} {str(p)!r}", total, {"inflated size": total})
    return {info.filename: info for info in infos}


def read_zip_member(zf: Any, name: str, what: str, max_bytes: int = MAX_DOCUMENT_BYTES) -> bytes:
    """The bytes of member ``name`` of the open ``zipfile.ZipFile`` ``zf``, refused by its declared size
    before it is inflated when over ``max_bytes`` (KeyError when there is no such member)."""
    info = zf.getinfo(name)
    if info.file_size > max_bytes:
        raise UnsafeDocumentError(f"{what}: member {name!r} inflates to {info.file_size} bytes, more than the "
                                  f"allowed {max_bytes}; give a file written by this project")
    with zf.open(info) as fh:
        data = fh.read(max_bytes + 1)
    if len(data) > max_bytes:
        raise UnsafeDocumentError(f"{what}: member {name!r} is more than the allowed {max_bytes} bytes; give a file written by this project")
    return data


# ---------------------------------------------------------------------------------------- .npz archives
#: an .npz (episode, plan) may inflate to at most max(INFLATE_RATIO x its size on disk, INFLATE_FLOOR)
INFLATE_RATIO = 4
INFLATE_FLOOR = 256 << 20


def inflate_limit(path: str | os.PathLike) -> int:
    """The most bytes the arrays of the .npz ``path`` may take once read."""
    return max(INFLATE_RATIO * Path(path).stat().st_size, INFLATE_FLOOR)


def npy_headers(path: str | os.PathLike, what: str, max_total: int | None = None) -> dict[str, tuple[tuple[int, ...], Any]]:
    """key -> (shape, dtype) of every array of the .npz ``path`` (``what``: its kind, "episode file"), read from each member's .npy header
    (``numpy.lib.format.read_magic`` and ``read_array_header_1_0`` / ``_2_0``) without reading any
    data, after :func:`check_zip` bounded the members' declared sizes by ``max_total`` (default
    :func:`inflate_limit`). Refused (UnsafeDocumentError): a member that is not a .npy array, an
    object (pickle) dtype, and an array whose declared shape needs more bytes than its member holds."""
    import zipfile

    import numpy as np
    from numpy.lib import format as npformat

    p = Path(path)
    infos = check_zip(p, what, inflate_limit(p) if max_total is None else max_total)
    label = f"{what} {str(p)!r}"
    out: dict[str, tuple[tuple[int, ...], Any]] = {}
    with zipfile.ZipFile(p) as zf:
        for name, info in infos.items():
            if not name.endswith(".npy"):
                raise UnsafeDocumentError(f"{label}: member {name!r} is not a .npy array")
            try:
                with zf.open(info) as fh:
                    version = npformat.read_magic(fh)
                    if version == (1, 0):
                        shape, _, dtype = npformat.read_array_header_1_0(fh)
                    elif version in ((2, 0), (3, 0)):
                        shape, _, dtype = npformat.read_array_header_2_0(fh)
                    else:
                        raise ValueError(f"version {version}")
            except (ValueError, OSError, EOFError, SyntaxError, zipfile.BadZipFile) as exc:
                raise UnsafeDocumentError(f"{label}: member {name!r} is not a .npy array ({str(exc)[:80]})") from None
            if dtype.hasobject:
                raise UnsafeDocumentError(f"{label} holds pickled objects ({name!r}), which are never loaded")
            nbytes = math.prod(shape) * dtype.itemsize
            if nbytes > info.file_size:
                raise UnsafeDocumentError(f"{label}: {name[:-4]!r} declares shape {shape} {dtype} ({nbytes} bytes), "
                                          f"more than its {info.file_size} bytes; the file is damaged")
            out[name[:-4]] = (tuple(int(x) for x in shape), np.dtype(dtype))
    return out
