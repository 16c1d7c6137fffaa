"""A persistent, content-addressed store of reference and mistake-variant renders (`Frame`s), shared by every
process that grades on this machine: `grader grade`, `grader batch`, the service's workers, `grader warm`.

An entry's name is the SHA-256 of the render's key (what the in-process caches key it by: scene digest,
lighting model, extra defines or mistake id, size, renderer settings, reference version) together with the
store's *environment* (the GL vendor, renderer and version strings of the context, the driver's settings, the
grader's version and a digest of the code that draws, the numpy and moderngl versions): a change to any of them
is a different name, so a different driver or grader never reads another's images.

File format (one file an entry, ``<sha256>.frame``): a magic line, a JSON header (the key and environment as
text, the image's shape, the encoding, the payload's length and CRC-32) and the payload: the coverage mask
packed to bits and the float32 RGBA values exactly as rendered, bit for bit (float16 is not exact, and an
approximate reference would change scores) -- of the covered pixels only, when every uncovered pixel holds
the same value (the clear colour; always, for the reference shaders), else of every pixel. Measured on this
machine (320x240, 56 % covered): 1.2 MB raw, 0.69 MB stored, ~1 ms to decode; zlib (level 1, bytes shuffled)
would save another ~40 % for ~2-5 ms a read, and a wrong submission reads dozens of frames. An entry may instead
hold named arrays (`put_arrays`, encoding ``arrays``: each array's dtype, shape and bytes, little-endian), data
derived from renders, such as where a mistake's variant differs from its reference (grader.grading.diagnosis);
an entry of one kind read as the other is a miss.

Guarantees:
- never a wrong image: a file whose magic, header, key, length or CRC do not match is a miss, and is removed;
- concurrent writers: an entry is written to a temporary file in the same folder and renamed over its name
  (``os.replace``, atomic on POSIX), so readers see a whole file or none, and two processes writing the same
  key leave one valid entry;
- bounded: when the folder holds more than ``max_bytes``, the least recently used entries (by mtime, which a
  hit refreshes) are removed down to 80 % of it. Each process re-counts the folder at its first write, every
  ``RECOUNT_EVERY`` writes and whenever its running count passes the bound;
- never an error: a folder that cannot be created or written makes the store read-only (or empty) for the
  process, with one warning in the log.

Deferred writing (``deferred=True``, what a grading worker's store does): :meth:`put` keeps the entry in memory
and returns; :meth:`flush` writes every entry kept so far, in the caller's thread. A sandbox worker flushes after
it has sent a job's reply and before it exits (grader.sandbox.pool), so a grade's result never waits for its
cache writes, nor do its draws and numpy share the process with them (a writer thread beside the grade cost a
cold `multiple-lights` grade ~5 %: it takes the GIL back at every write; the same entries written at once after
it took 0.05 s). Kept entries are written at once when they pass `DEFERRED_MAX_BYTES`, and at exit. The
process's own reads never need them: its caches keep what they stored in memory.

Settings (environment, read when a store is opened): ``GRADER_CACHE_DIR`` -- the folder, or ``off`` for no
persistent store; unset, the caller's default (the service: ``<data>/render-cache``; the command line: the
user's cache folder, ``$XDG_CACHE_HOME/grader`` or ``~/.cache/grader``). ``GRADER_CACHE_MAX_MB`` -- the bound,
MiB (default `DEFAULT_MAX_MB`).
"""

from __future__ import annotations

import atexit
import hashlib
import json
import logging
import math
import os
import tempfile
import time
import zlib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from grader.core.errors import InputError
from grader.engine.render import Frame

log = logging.getLogger(__name__)

ENV_DIR = "GRADER_CACHE_DIR"
ENV_MAX_MB = "GRADER_CACHE_MAX_MB"
OFF = "off"
DEFAULT_MAX_MB = 2048
"""The default bound, MiB: `grader warm --all` fills about 65 % of it (1.3 GiB: README, "Render cache")."""
SUFFIX = ".frame"
MAGIC = b"grader-frame 1\n"
ARRAYS = "arrays"
"""The encoding of an entry of named arrays (FrameStore.put_arrays) instead of a frame."""
RECOUNT_EVERY = 64
"""Writes after which a process re-counts the folder (other processes write to it too)."""
STALE_TMP_S = 600.0
"""Temporary files older than this (a writer that died mid-write) are removed when the folder is counted."""
DEFERRED_MAX_BYTES = 256 * 2**20
"""Bytes of deferred entries (FrameStore(deferred=True)) past which they are written at once."""
_NAMES_KEPT = 4096
"""Keys whose text and file name a store keeps (FrameStore._name)."""
_LOW_WATER = 0.8
_OTHER_KIND = object()
"""FrameStore._decode of an entry that holds arrays where a frame was asked for, or the other way round."""
_PIXEL = np.dtype((np.void, 16))
"""One RGBA float32 pixel as an opaque 16-byte element."""


def user_cache_dir() -> Path:
    """The user's cache folder for the grader: ``$XDG_CACHE_HOME/grader``, else ``~/.cache/grader``."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "grader"


def parse_cache_dir(value: str | None, default: Path | None) -> Path | None:
    """A cache-folder setting: `default` when unset or blank, None for ``off``, else the folder."""
    value = (value or "").strip()
    if not value:
        return default
    if value.lower() == OFF:
        return None
    return Path(value).expanduser().resolve()


def cache_dir_setting(default: Path | None) -> Path | None:
    """The store's folder: ``GRADER_CACHE_DIR`` when set (None for ``off``), else `default` (None: no store)."""
    return parse_cache_dir(os.environ.get(ENV_DIR), default)


def max_bytes_setting() -> int:
    """``GRADER_CACHE_MAX_MB`` in bytes (default DEFAULT_MAX_MB); InputError naming the variable if it is not a
    whole number of MiB >= 1."""
    value = os.environ.get(ENV_MAX_MB, "").strip()
    if not value:
        return DEFAULT_MAX_MB * 2**20
    try:
        mb = int(value)
    except ValueError:
        mb = 0
    if mb < 1:
        raise InputError(f"must be a whole number of MiB, at least 1 (got {value!r})", field=ENV_MAX_MB)
    return mb * 2**20


def source_digest(*paths: Path) -> str:
    """A digest of the named files and of every ``*.py`` in the named folders (names and contents)."""
    h = hashlib.sha256()
    for path in paths:
        files = sorted(path.glob("*.py")) if path.is_dir() else [path]
        for file in files:
            h.update(file.name.encode() + b"\0" + file.read_bytes() + b"\0")
    return h.hexdigest()[:16]


@dataclass
class StoreStats:
    """What one process did with a store: reads that found an entry, reads that did not, entries written."""

    hits: int = 0
    misses: int = 0
    writes: int = 0
    bytes_written: int = 0
    removed_corrupt: int = 0
    evicted: int = 0


class FrameStore:
    """Frames on disk by key: :meth:`get` (None on a miss) and :meth:`put`. See the module docstring."""

    def __init__(self, directory: Path, *, environment: tuple, max_bytes: int | None = None,
                 deferred: bool = False) -> None:
        self.directory = Path(directory)
        self.environment = tuple(environment)
        self.max_bytes = max_bytes_setting() if max_bytes is None else int(max_bytes)
        self.stats = StoreStats()
        self._counted: int | None = None  # bytes in the folder at the last count, plus this process's writes since
        self._writes_since_count = 0
        self._writable = True
        self.deferred = deferred
        self._pending: list[tuple[Callable[..., None], tuple]] = []  # deferred writes, in order
        self._pending_bytes = 0
        self._pending_pid = os.getpid()  # a fork's child does not write its parent's pending entries
        self._at_exit = False
        self._names: dict[tuple, tuple[str, Path]] = {}

    # --- names -----------------------------------------------------------------------------------------------

    def _text(self, key: tuple) -> str:
        return self._name(key)[0]

    def path(self, key: tuple) -> Path:
        """The file of `key`'s entry (it may not exist)."""
        return self._name(key)[1]

    def _name(self, key: tuple) -> tuple[str, Path]:
        """(the key as text, the entry's file): worked out once for a key read and then written (a miss)."""
        key = tuple(key)
        try:
            name = self._names.get(key)
            kept = True
        except TypeError:  # an unhashable part: named, not kept
            name, kept = None, False
        if name is None:
            text = repr((self.environment, key))
            name = (text, self.directory / (hashlib.sha256(text.encode()).hexdigest() + SUFFIX))
            if kept:
                if len(self._names) >= _NAMES_KEPT:
                    self._names.clear()
                self._names[key] = name
        return name

    # --- reading ---------------------------------------------------------------------------------------------

    def get(self, key: tuple) -> Frame | None:
        """The frame stored under `key`, or None (no entry, or one that is unreadable: it is removed)."""
        found = self._read(key, arrays=False)
        return found if isinstance(found, Frame) else None

    def get_arrays(self, key: tuple) -> dict[str, np.ndarray] | None:
        """The arrays stored under `key` by put_arrays (read-only, by name), or None (as :meth:`get`)."""
        found = self._read(key, arrays=True)
        return found if isinstance(found, dict) else None

    def _read(self, key: tuple, *, arrays: bool) -> Frame | dict[str, np.ndarray] | object | None:
        path = self.path(key)
        try:
            data = path.read_bytes()
        except OSError:
            self.stats.misses += 1
            return None
        decoded = self._decode(data, self._text(key), arrays)
        if decoded is _OTHER_KIND:
            self.stats.misses += 1
            return None
        if decoded is None:
            self.stats.misses += 1
            self.stats.removed_corrupt += 1
            log.warning("render cache: removed an unreadable entry %s", path)
            _unlink(path)
            return None
        self.stats.hits += 1
        try:
            os.utime(path)  # least recently used goes first
        except OSError:
            pass
        return decoded

    @staticmethod
    def _decode(data: bytes, text: str, arrays: bool = False) -> Frame | dict[str, np.ndarray] | object | None:
        try:
            if not data.startswith(MAGIC):
                return None
            end = data.index(b"\n", len(MAGIC))
            header = json.loads(data[len(MAGIC):end])
            if header.get("key") != text:
                return None
            payload = memoryview(data)[end + 1:]
            if len(payload) != header["length"] or zlib.crc32(payload) != header["crc32"]:
                return None
            if arrays != (header["encoding"] == ARRAYS):  # an entry of the other kind: a miss, not damage
                return _OTHER_KIND
            if arrays:
                return _unpack_arrays(payload, header)
            h, w = (int(v) for v in header["shape"])
            return _unpack(payload, h, w, header["encoding"])
        except (ValueError, KeyError, TypeError, json.JSONDecodeError):
            return None

    # --- writing ---------------------------------------------------------------------------------------------

    def put(self, key: tuple, frame: Frame) -> None:
        """Store `frame` under `key` (replacing an entry of the same key); never raises for the file system.
        Deferred, the file is written by the next flush() (the frame must not change meanwhile: frames never do)."""
        if not self._writable:
            return
        _check_frame(frame)
        self._submit(self._put_frame, (key, frame), int(np.asarray(frame.colour).nbytes))

    def _put_frame(self, key: tuple, frame: Frame) -> None:
        encoding, payload = _pack(frame)
        self._write(key, {"shape": list(frame.coverage.shape), "encoding": encoding}, payload)
    def put_arrays(self, key: tuple, arrays: Mapping[str, np.ndarray]) -> None:
        """Store named numpy arrays (numeric or bool, any shape) under `key`, bit for bit, as :meth:`put` does a
        frame: data derived from renders (grader.grading.diagnosis's variant differences)."""
        if not self._writable:
            return
        arrays = {name: np.asarray(array) for name, array in arrays.items()}
        for name, a in arrays.items():
            if a.dtype.kind not in "biuf":
                raise ValueError(f"array {name!r}: dtype {a.dtype} cannot be stored")
        self._submit(self._put_arrays, (key, arrays), sum(a.nbytes for a in arrays.values()))

    def _put_arrays(self, key: tuple, arrays: dict[str, np.ndarray]) -> None:
        layout, parts = [], []
        for name, array in arrays.items():
            a = np.ascontiguousarray(array)
            a = a.astype(a.dtype.newbyteorder("<"), copy=False)
            layout.append({"name": name, "dtype": a.dtype.str, "shape": list(a.shape), "bytes": a.nbytes})
            parts.append(_bytes_of(a))
        self._write(key, {"shape": [], "encoding": ARRAYS, "arrays": layout}, parts)

    def flush(self) -> None:
        """Write every deferred entry now, in this thread (nothing to do when not deferred). An entry that cannot
        be written is logged and lost (a cache loses one entry); never raises for the file system."""
        self._forget_if_forked()
        while self._pending:
            pending, self._pending, self._pending_bytes = self._pending, [], 0
            for write, args in pending:
                _logged(write, *args)

    def _forget_if_forked(self) -> None:
        """In a fork's child, drop the deferred entries: they are its parent's to write."""
        if os.getpid() != self._pending_pid:
            self._pending, self._pending_bytes, self._pending_pid = [], 0, os.getpid()

    @property
    def pending(self) -> int:
        """Deferred entries not yet written."""
        return len(self._pending) if os.getpid() == self._pending_pid else 0

    def _submit(self, write: Callable[..., None], args: tuple, size: int) -> None:
        if not self.deferred:
            write(*args)
            return
        if not self._at_exit:
            atexit.register(self.flush)
            self._at_exit = True
        self._forget_if_forked()
        self._pending.append((write, args))
        self._pending_bytes += size
        if self._pending_bytes > DEFERRED_MAX_BYTES:
            self.flush()

    def _write(self, key: tuple, fields: dict, parts: list[memoryview]) -> None:
        """Write the entry: the header, then the payload's parts in order (written as they are, not joined)."""
        length, crc = 0, 0
        for part in parts:
            length += len(part)
            crc = zlib.crc32(part, crc)
        head = MAGIC + json.dumps({"key": self._text(key), **fields, "length": length, "crc32": crc}).encode() + b"\n"
        path = self.path(key)
        try:
            self.directory.mkdir(parents=True, exist_ok=True)
            fd, tmp = tempfile.mkstemp(dir=self.directory, prefix=".", suffix=".tmp")
            try:
                with os.fdopen(fd, "wb") as f:
                    f.write(head)
                    for part in parts:
                        f.write(part)
                os.replace(tmp, path)
            except BaseException:
                _unlink(Path(tmp))
                raise
        except OSError as exc:
            self._writable = False
            log.warning("render cache: cannot write to %s (%s); it is read-only for this process", self.directory,
                        exc)
            return
        self.stats.writes += 1
        self.stats.bytes_written += len(head) + length
        self._writes_since_count += 1
        if self._counted is None or self._writes_since_count >= RECOUNT_EVERY:
            self._counted = self.size_bytes()
            self._writes_since_count = 0
        else:
            self._counted += len(head) + length
        if self._counted > self.max_bytes:
            self.evict()

    # --- the folder ------------------------------------------------------------------------------------------

    def _entries(self) -> list[tuple[float, int, Path]]:
        """(mtime, bytes, path) of every entry; removes temporary files a dead writer left."""
        out = []
        now = time.time()
        try:
            items = list(os.scandir(self.directory))
        except OSError:
            return []
        for item in items:
            try:
                st = item.stat()
            except OSError:
                continue  # removed meanwhile
            if item.name.endswith(SUFFIX):
                out.append((st.st_mtime, st.st_size, Path(item.path)))
            elif item.name.endswith(".tmp") and now - st.st_mtime > STALE_TMP_S:
                _unlink(Path(item.path))
        return out

    def size_bytes(self) -> int:
        """Bytes in the folder's entries now."""
        return sum(size for _, size, _ in self._entries())

    def count(self) -> int:
        """Entries in the folder now."""
        return len(self._entries())

    def evict(self) -> int:
        """Remove the least recently used entries until the folder holds at most 80 % of `max_bytes`; how many."""
        entries = sorted(self._entries(), key=lambda e: e[0])
        total = sum(size for _, size, _ in entries)
        removed = 0
        if total > self.max_bytes:
            goal = self.max_bytes * _LOW_WATER
            for _, size, path in entries:
                if total <= goal:
                    break
                _unlink(path)
                total -= size
                removed += 1
        self._counted, self._writes_since_count = total, 0
        self.stats.evicted += removed
        return removed


def _logged(write: Callable[..., None], *args: Any) -> None:
    """write(*args), an error logged, not raised: a cache loses one entry (the file system's errors are handled)."""
    try:
        write(*args)
    except Exception:
        log.exception("render cache: an entry could not be written")


def _check_frame(frame: Frame) -> None:
    colour, coverage = np.shape(frame.colour), np.shape(frame.coverage)
    if len(colour) != 3 or colour[2] != 4 or coverage != colour[:2]:
        raise ValueError(f"a frame's colour must be (H, W, 4) with an (H, W) coverage, not {colour} and {coverage}")


def _pack(frame: Frame) -> tuple[str, list[memoryview]]:
    """(encoding, payload parts in order) of a frame: the coverage mask packed to bits, then either ``sparse`` --
    one RGBA value every uncovered pixel has (bitwise) and the covered pixels' RGBA in row order -- or, when the
    uncovered pixels differ, ``dense``: every pixel's RGBA. float32 little-endian throughout, bit-exact (the frame
    checked by put: _check_frame)."""
    colour = np.ascontiguousarray(frame.colour, dtype="<f4")
    coverage = np.asarray(frame.coverage, dtype=bool)
    pixels = colour.reshape(-1).view(_PIXEL)  # a pixel's 16 bytes as one element: copied bit for bit, fast
    flat = coverage.ravel()
    mask = memoryview(np.packbits(flat).tobytes())
    uncovered = np.flatnonzero(~flat)
    if uncovered.size == 0:
        return "sparse", [mask, memoryview(bytes(16)), _bytes_of(pixels)]
    halves = colour.reshape(-1).view("<u8").reshape(-1, 2)  # bitwise comparison, 8 bytes at a time
    first = halves[uncovered[0]]
    if bool(np.all((halves[:, 0] == first[0]) | flat)) and bool(np.all((halves[:, 1] == first[1]) | flat)):
        return "sparse", [mask, _bytes_of(pixels[uncovered[0]:uncovered[0] + 1]), _bytes_of(pixels[flat])]
    return "dense", [mask, _bytes_of(pixels)]


def _bytes_of(a: np.ndarray) -> memoryview:
    """The bytes of a contiguous array, not copied."""
    return np.ascontiguousarray(a).reshape(-1).view(np.uint8).data


def _unpack(payload: memoryview, h: int, w: int, encoding: str) -> Frame | None:
    """The frame `_pack` made, or None if the payload does not fit its shape and encoding."""
    n = h * w
    mask_bytes = (n + 7) // 8
    if len(payload) < mask_bytes:
        return None
    flat = np.unpackbits(np.frombuffer(payload[:mask_bytes], dtype=np.uint8), count=n).view(bool)
    rest = payload[mask_bytes:]
    if encoding == "dense":
        if len(rest) != n * 16:
            return None
        pixels = np.frombuffer(rest, dtype="<f4").astype(np.float32)
    elif encoding == "sparse":
        if len(rest) != 16 + int(np.count_nonzero(flat)) * 16:
            return None
        pixels = np.empty(n * 4, dtype=np.float32)
        cells = pixels.view(_PIXEL)
        cells[:] = np.frombuffer(rest[:16], dtype=_PIXEL)
        cells[flat] = np.frombuffer(rest[16:], dtype=_PIXEL)
    else:
        return None
    return Frame(pixels.reshape(h, w, 4), flat.reshape(h, w))


def _unpack_arrays(payload: memoryview, header: dict) -> dict[str, np.ndarray] | None:
    """The arrays put_arrays stored (read-only views of `payload`), or None if the layout does not fit it."""
    out: dict[str, np.ndarray] = {}
    offset = 0
    for item in header["arrays"]:
        dtype, shape, size = np.dtype(item["dtype"]), tuple(int(v) for v in item["shape"]), int(item["bytes"])
        if dtype.kind not in "biuf" or size != dtype.itemsize * math.prod(shape) or \
                offset + size > len(payload):
            return None
        out[str(item["name"])] = np.frombuffer(payload[offset:offset + size], dtype=dtype).reshape(shape)
        offset += size
    return out if offset == len(payload) else None


def _unlink(path: Path) -> None:
    try:
        path.unlink()
    except OSError:
        pass  # another process removed it first, or the folder is read-only


__all__ = ["FrameStore", "StoreStats", "cache_dir_setting", "max_bytes_setting", "source_digest",
           "user_cache_dir", "ENV_DIR", "ENV_MAX_MB", "OFF", "DEFAULT_MAX_MB"]
