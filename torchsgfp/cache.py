"""The package's one disk cache: a folder of entries, written atomically, bounded in size.

Every disk cache of torchsgfp goes through here: trained Hilbert maps (:mod:`torchsgfp.maps.datasets`),
the planner's coarse grids with their route graphs (:mod:`torchsgfp.offset`) and fitted body
spheres (:mod:`torchsgfp.robots.spheres`).

- **Where**: ``$TORCHSGFP_CACHE``, else ``$XDG_CACHE_HOME/torchsgfp`` (``~/.cache/torchsgfp``).
- **Keys**: an entry is the file ``<kind>-<key><suffix>``, its key a SHA-256 (:func:`key`) over
  everything that built it, the caller's format version included, so two entries built
  differently never share a name.
- **Atomic**: an entry is written to a temporary file in the folder and renamed into place; a
  reader sees it whole or not at all. An entry that does not read is removed and rebuilt.
- **Bounded**: after each write the folder is trimmed to ``$TORCHSGFP_CACHE_LIMIT`` bytes (a number,
  optionally with a ``K``, ``M`` or ``G`` suffix, powers of 1000; default ``1G``, ``0`` writes
  nothing), least recently used entries first (a read counts as a use).
- **Only saved states**: a module (a map) is cached from by content (:func:`saved_fingerprint`)
  only while its tensors are those it had when last saved or loaded (:func:`mark_saved`); a map
  changed since (a training step, a finite difference) writes nothing.
"""
from __future__ import annotations

import hashlib
import logging
import os
import re
import time
import uuid
import weakref
from pathlib import Path
from typing import Any, Callable, TypeVar

import numpy as np
import torch
from torch import nn

from .errors import InvalidInputError

log = logging.getLogger(__name__)

T = TypeVar("T")

LIMIT_VARIABLE = "TORCHSGFP_CACHE_LIMIT"
DEFAULT_LIMIT = "1G"  # bytes: at most 10^9 on disk unless $TORCHSGFP_CACHE_LIMIT says otherwise
STALE_TEMPORARY_S = 3600.0  # a temporary file this old is a crashed writer's leftover, not one being written
_UNITS = {"": 1, "K": 10**3, "M": 10**6, "G": 10**9, "T": 10**12}


def cache_dir() -> str:
    """The cache folder: ``$TORCHSGFP_CACHE``, else ``$XDG_CACHE_HOME/torchsgfp``."""
    root = os.environ.get("TORCHSGFP_CACHE")
    if not root:
        root = os.path.join(os.environ.get("XDG_CACHE_HOME", os.path.expanduser("~/.cache")), "torchsgfp")
    return root


def size_limit() -> int:
    """Bytes the cache folder may hold: ``$TORCHSGFP_CACHE_LIMIT`` (``"500M"``, ``"2G"``, ``"123456"``),
    default :data:`DEFAULT_LIMIT`.

    Raises:
        InvalidInputError: the variable is not a size.
    """
    text = os.environ.get(LIMIT_VARIABLE) or DEFAULT_LIMIT
    match = re.fullmatch(r"\s*(\d+(?:\.\d*)?)\s*([KMGT]?)B?\s*", text, re.IGNORECASE)
    if not match:
        raise InvalidInputError(f"${LIMIT_VARIABLE} must be a size in bytes such as 500M or 2G, got {text!r}")
    return int(float(match[1]) * _UNITS[match[2].upper()])


def key(*parts: Any) -> str:
    """A hex SHA-256 (24 digits) over ``parts``, each hashed by kind: a tensor or array by its dtype,
    shape and bytes (wherever it lives), a :class:`~pathlib.Path` by the file's bytes, ``bytes`` as
    they are, anything else by its ``repr`` (dicts with their keys sorted: insertion order is no part of a key). Each part is tagged and length-prefixed, so different
    sequences of parts never hash alike by concatenation."""
    digest = hashlib.sha256()
    for part in parts:
        if isinstance(part, torch.Tensor):
            part = part.detach().cpu().contiguous()
            tag, data = f"tensor {part.dtype} {tuple(part.shape)}", part.reshape(-1).view(torch.uint8).numpy()
        elif isinstance(part, np.ndarray):
            tag, data = f"array {part.dtype} {part.shape}", np.ascontiguousarray(part).view(np.uint8)
        elif isinstance(part, Path):
            tag, data = "file", _file_digest(part)
        elif isinstance(part, (bytes, bytearray)):
            tag, data = "bytes", bytes(part)
        else:
            tag, data = "repr", repr(_sorted(part)).encode()
        digest.update(f"{tag} {len(data)}:".encode())
        digest.update(data)
    return digest.hexdigest()[:24]


def _sorted(value: Any) -> Any:
    """``value`` with every dict in it (within lists and tuples too) as a tuple of its items sorted by key."""
    if isinstance(value, dict):
        return tuple(sorted(((repr(k), _sorted(v)) for k, v in value.items())))
    if isinstance(value, (list, tuple)):
        return type(value)(_sorted(v) for v in value)
    return value


def _file_digest(path: Path) -> bytes:
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.digest()


def fingerprint(module: nn.Module) -> str:
    """:func:`key` over ``module``'s type and its state dict (names, tensors, extra state)."""
    state = module.state_dict()
    return key(type(module).__qualname__, *[p for name, value in state.items() for p in (name, value)])


# module -> (cheap token of its tensors, fingerprint) as last saved or loaded
_SAVED: "weakref.WeakKeyDictionary[nn.Module, tuple[tuple, str]]" = weakref.WeakKeyDictionary()


def state_token(module: nn.Module) -> tuple:
    """Which tensors ``module`` holds and how often each was changed in place: equal tokens, equal contents."""
    return tuple((t.data_ptr(), t._version, t.dtype, tuple(t.shape), str(t.device))
                 for t in (*module.parameters(), *module.buffers()))


def mark_saved(module: nn.Module) -> None:
    """Record ``module``'s tensors as saved (or just loaded): derived entries may be disk-cached for it."""
    _SAVED[module] = (state_token(module), fingerprint(module))


def saved_fingerprint(module: nn.Module) -> str | None:
    """``module``'s :func:`fingerprint` while its contents are those last :func:`mark_saved`, else
    None (never saved, or changed since). Hashes the tensors only when they were replaced or
    changed in place (moved to another device, say)."""
    saved = _SAVED.get(module)
    if saved is None:
        return None
    token, print_ = saved
    if state_token(module) == token:
        return print_
    if fingerprint(module) != print_:
        return None
    _SAVED[module] = (state_token(module), print_)  # the same contents, elsewhere
    return print_


def entry_path(kind: str, entry_key: str, suffix: str) -> Path:
    """Where the entry ``kind``, ``entry_key`` lives: ``<cache_dir()>/<kind>-<entry_key><suffix>``."""
    return Path(cache_dir()) / f"{kind}-{entry_key}{suffix}"


def read(kind: str, entry_key: str, suffix: str, load: Callable[[Path], T]) -> T | None:
    """``load(path)`` of the entry, or None when there is none. An entry that ``load`` fails on
    (truncated, from another format) is removed. A read marks the entry as just used."""
    path = entry_path(kind, entry_key, suffix)
    if not path.is_file():
        return None
    try:
        value = load(path)
    except Exception as exc:  # noqa: BLE001 - an unreadable entry of any kind is rebuilt, not fatal
        log.warning("removing unreadable cache entry %s (%s)", path, exc)
        _remove(path)
        return None
    try:
        os.utime(path)
    except OSError:
        pass  # evicted meanwhile, or a read-only folder: the value still stands
    return value


def write(kind: str, entry_key: str, suffix: str, save: Callable[[Path], None]) -> Path | None:
    """``save(tmp)`` then rename ``tmp`` to the entry's path, atomically, and trim the folder to
    :func:`size_limit`, least recently used first. Returns the entry's path, or None where nothing
    was kept (a limit of 0, an entry alone over the limit, a read-only or full folder)."""
    limit = size_limit()
    if limit == 0:
        return None
    path = entry_path(kind, entry_key, suffix)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.{uuid.uuid4().hex[:8]}.tmp")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        save(tmp)
        if tmp.stat().st_size > limit:
            _remove(tmp)
            return None
        os.replace(tmp, path)
    except OSError as exc:
        log.warning("not caching %s (%s)", path, exc)
        _remove(tmp)
        return None
    trim(limit)
    return path if path.is_file() else None


_ENTRY = re.compile(r"[a-z]+-[0-9a-f]{24,64}\.[a-z]+")  # <kind>-<key><suffix>: what write() names
_TEMPORARY = re.compile(r"\.[a-z]+-[0-9a-f]{24,64}\.[a-z]+\.\d+\.[0-9a-f]{8}\.tmp")  # write()'s files in flight
_LEGACY = ("spheres", re.compile(r"[0-9a-f]{64}\.json"))  # fitted spheres as cached before this module


def _entries() -> list[tuple[int, int, str]]:
    """``(mtime ns, bytes, path)`` of every file of the cache folder that this module wrote (nothing
    else there is touched): entries, temporary files left by a crashed writer, legacy sphere fits."""
    now, out = time.time(), []
    root = cache_dir()
    for folder, pattern in ((root, None), (os.path.join(root, _LEGACY[0]), _LEGACY[1])):
        try:
            names = os.listdir(folder)
        except OSError:
            continue
        for name in names:
            temporary = pattern is None and _TEMPORARY.fullmatch(name)
            if not (temporary or (_ENTRY if pattern is None else pattern).fullmatch(name)):
                continue
            path = os.path.join(folder, name)
            try:
                stat = os.stat(path)
            except OSError:
                continue  # removed by another process meanwhile
            if not temporary or now - stat.st_mtime > STALE_TEMPORARY_S:  # a recent one is being written
                out.append((stat.st_mtime_ns, stat.st_size, path))
    return out


def trim(limit: int | None = None) -> None:
    """Remove the least recently used entries of the cache folder until they take at most ``limit``
    bytes (default :func:`size_limit`). Only files this module names are counted or removed."""
    limit = size_limit() if limit is None else limit
    files = _entries()
    total = sum(size for _, size, _ in files)
    for _, size, path in sorted(files):
        if total <= limit:
            break
        _remove(Path(path))
        total -= size


def _remove(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass


__all__ = ["cache_dir", "size_limit", "key", "fingerprint", "state_token", "mark_saved", "saved_fingerprint", "entry_path", "read",
           "write", "trim", "LIMIT_VARIABLE", "DEFAULT_LIMIT"]
