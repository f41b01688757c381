"""Telemetry logs (.tlog): a writer and a struct-of-arrays reader.

A tlog is a sequence of records, each an 8-byte big-endian count of
microseconds followed by one raw MAVLink packet (v1 or v2, signed or not). pymavlink's ``mavutil``
and ``mavlogdump.py`` read it; so does :func:`read_tlog`, which turns it into
``{message name: {field: ndarray}}`` for the identification tools.

The writer keeps records in memory and writes them with one ``write`` call at
most ``flush_interval_s`` apart (wall clock) and on :meth:`TlogWriter.close`,
so a process killed with SIGKILL leaves a log that is complete up to its last
flush, with at worst one truncated record at its end (which the reader drops).
When to flush does not change what is written: two runs with the same seed
give byte-identical files.
"""

from __future__ import annotations

import io
import os
import struct
import time
from typing import BinaryIO

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from sitl.errors import HeliSitlError

#: The fixed epoch of the stamps in tlogs the simulator writes, in us since
#: 1970-01-01: zero, so a stamp *is* the simulation time (mavlogdump shows dates
#: in January 1970). SYSTEM_TIME carries a plausible date instead
#: (:data:`mavlink_bridge.vehicle.UNIX_EPOCH_US` + simulation time).
TLOG_EPOCH_US = 0

_STAMP = struct.Struct(">Q")
_SIGNED = 0x01


class TlogError(HeliSitlError):
    """A tlog cannot be read (missing file, not a tlog)."""


def check_tlog_target(path, protect=()) -> None:
    """Refuse (:class:`TlogError`) to write a tlog over something that is not one.

    ``path`` must not be the same file as any of ``protect`` (the run's inputs),
    and if it names an existing non-empty regular file, that file must look like
    a tlog (an 8-byte stamp, then a MAVLink magic byte 0xFD or 0xFE); overwriting
    an earlier tlog (rerunning a scenario) is allowed.
    """
    target = os.fspath(path)
    for other in protect or ():
        if other is None or not isinstance(other, (str, os.PathLike)):
            continue
        other = os.fspath(other)
        try:
            same = os.path.samefile(target, other)
        except OSError:        # one of them does not exist (yet)
            same = os.path.realpath(target) == os.path.realpath(other)
        if same:
            raise TlogError(f"tlog {target!r} is the same file as the input {other!r}; "
                            "refusing to overwrite it (choose another --tlog path)")
    try:
        if not os.path.isfile(target) or os.path.getsize(target) == 0:
            return
        with open(target, "rb") as f:
            head = f.read(9)
    except OSError:
        return                 # the open for writing reports what is wrong
    if len(head) < 9 or head[8] not in (0xFD, 0xFE):
        raise TlogError(f"{target!r} exists and is not a tlog; refusing to overwrite it "
                        "(remove it or choose another --tlog path)")


class TlogWriter:
    """Append records to a tlog.

    Parameters
    ----------
    path_or_file : str, os.PathLike or binary file object
        Where to write. A path is opened (truncated) by the writer and closed by
        :meth:`close`; a file object is only flushed, never closed.
    flush_interval_s : float
        Longest wall-clock time a record stays in memory.
    protect : iterable of paths
        Input files of the run (inputs CSV, parameter file): the writer refuses to
        open a path that is one of them. A path is also refused when it names an
        existing non-empty file that is not a tlog (see :func:`check_tlog_target`).
    """

    def __init__(self, path_or_file, flush_interval_s: float = 0.5, protect=()):
        if isinstance(path_or_file, (str, os.PathLike)):
            check_tlog_target(path_or_file, protect)
            try:
                self._file: BinaryIO = open(path_or_file, "wb", buffering=0)
            except OSError as exc:
                raise TlogError(f"cannot write tlog {os.fspath(path_or_file)!r}: {exc.strerror}") from None
            self._owns = True
        else:
            self._file = path_or_file
            self._owns = False
        self._pending: list[bytes] = []
        self._interval = float(flush_interval_s)
        self._last_flush = time.monotonic()
        self.records = 0
        self.bytes = 0

    def write(self, stamp_us: int, packet: bytes) -> None:
        """Add one record: ``stamp_us`` (int, us since the epoch) and one raw packet."""
        self._pending.append(_STAMP.pack(stamp_us) + packet)
        self.records += 1
        self.bytes += 8 + len(packet)
        if len(self._pending) >= 4096 or time.monotonic() - self._last_flush >= self._interval:
            self.flush()

    def maybe_flush(self) -> None:
        """Flush if the last flush is older than the interval (call it when idle)."""
        if self._pending and time.monotonic() - self._last_flush >= self._interval:
            self.flush()

    def flush(self) -> None:
        """Write every pending record to the file now, in one ``write`` call."""
        self._last_flush = time.monotonic()
        if not self._pending:
            return
        data = b"".join(self._pending)
        self._pending.clear()
        view = memoryview(data)
        while view:
            n = self._file.write(view)
            if n is None:  # non-blocking file object that would block
                continue
            view = view[n:]
        if not self._owns:
            self._file.flush()

    def close(self) -> None:
        """Flush and, if the writer opened the file, close it."""
        if self._file is None:
            return
        self.flush()
        if self._owns:
            self._file.close()
        self._file = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


# --------------------------------------------------------------------------- reader

_NP_CODES = {
    "B": "u1", "b": "i1", "H": "<u2", "h": "<i2", "I": "<u4", "i": "<i4",
    "Q": "<u8", "q": "<i8", "f": "<f4", "d": "<f8", "c": "S1",
}


def _message_dtype(cls) -> tuple[np.dtype, list[str]]:
    """numpy dtype of a message's full (untruncated) payload in wire order."""
    fmt = cls.unpacker.format.lstrip("<")
    tokens = []
    count = ""
    for ch in fmt:
        if ch.isdigit():
            count += ch
            continue
        tokens.append((int(count) if count else 1, ch))
        count = ""
    names = list(cls.ordered_fieldnames)
    if len(tokens) != len(names):  # pragma: no cover - pymavlink layout changed
        raise RuntimeError(f"cannot map {cls.msgname} format {fmt!r} to fields {names}")
    fields = []
    for name, (n, code) in zip(names, tokens):
        if code == "s":
            fields.append((name, f"S{n}"))
        elif n == 1:
            fields.append((name, _NP_CODES[code]))
        else:
            fields.append((name, _NP_CODES[code], (n,)))
    dtype = np.dtype(fields)
    if dtype.itemsize != cls.unpacker.size:  # pragma: no cover
        raise RuntimeError(f"dtype size mismatch for {cls.msgname}")
    return dtype, list(cls.fieldnames)


_DTYPES: dict[int, tuple[np.dtype, list[str]]] = {}


def _dtype_for(msg_id: int):
    entry = _DTYPES.get(msg_id)
    if entry is None:
        entry = _message_dtype(mavlink2.mavlink_map[msg_id])
        _DTYPES[msg_id] = entry
    return entry


def _crc_ok(buf: bytes, start: int, end_crc: int, crc_extra: int) -> bool:
    crc = mavlink2.x25crc(buf[start + 1:end_crc])
    crc.accumulate(bytes((crc_extra,)))
    return crc.crc == (buf[end_crc] | (buf[end_crc + 1] << 8))


def _record_at(data: bytes, pos: int):
    """Parse the record at ``pos``; return (msg_id, payload, sys, comp, next_pos) or None."""
    n = len(data)
    if pos + 9 > n:
        return None
    magic = data[pos + 8]
    p = pos + 8
    if magic == 0xFD:
        if p + 10 > n:
            return None
        plen = data[p + 1]
        iflags = data[p + 2]
        sysid, compid = data[p + 5], data[p + 6]
        msg_id = data[p + 7] | (data[p + 8] << 8) | (data[p + 9] << 16)
        hdr = 10
        end = p + hdr + plen + 2 + (13 if iflags & _SIGNED else 0)
    elif magic == 0xFE:
        if p + 6 > n:
            return None
        plen = data[p + 1]
        sysid, compid, msg_id = data[p + 3], data[p + 4], data[p + 5]
        hdr = 6
        end = p + hdr + plen + 2
    else:
        return None
    if end > n:
        return None
    cls = mavlink2.mavlink_map.get(msg_id)
    if cls is None:
        return ("unknown", None, sysid, compid, end)
    if not _crc_ok(data, p, p + hdr + plen, cls.crc_extra):
        return None
    return (msg_id, data[p + hdr:p + hdr + plen], sysid, compid, end)


def read_tlog(path_or_file, stats: dict | None = None) -> dict[str, dict[str, np.ndarray]]:
    """Read a tlog into struct-of-arrays form.

    Parameters
    ----------
    path_or_file : str, os.PathLike, bytes or binary file object
        The log.
    stats : dict, optional
        If given, filled with ``records`` (read), ``unknown`` (message ids not in
        the common dialect, skipped), ``corrupt_bytes`` (bytes skipped while
        resynchronising after a damaged record) and ``truncated_tail`` (bytes of
        an incomplete last record).

    Returns
    -------
    dict
        ``{message name: {field: ndarray, "_time_s": ndarray, "_srcSystem":
        ndarray, "_srcComponent": ndarray}}``. Numeric fields are arrays of the
        wire type (arrays in the message give 2-D arrays, one row per message);
        ``char[]`` fields are arrays of ``str``. ``_time_s`` is the record stamp
        in seconds, as written (for logs the simulator writes this is the
        simulation time; for a ground station's log, its wall clock).
    """
    if isinstance(path_or_file, (bytes, bytearray, memoryview)):
        data = bytes(path_or_file)
    elif isinstance(path_or_file, (str, os.PathLike)):
        try:
            with open(path_or_file, "rb") as f:
                data = f.read()
        except OSError as exc:
            raise TlogError(f"cannot read tlog {os.fspath(path_or_file)!r}: {exc.strerror}") from None
    elif isinstance(path_or_file, io.IOBase) or hasattr(path_or_file, "read"):
        data = path_or_file.read()
    else:
        raise TypeError("read_tlog wants a path, bytes or a binary file object")

    groups: dict[int, list] = {}
    stamps: dict[int, list] = {}
    srcs: dict[int, list] = {}
    unknown = corrupt = 0
    pos = 0
    n = len(data)
    records = 0
    tail = 0
    while pos < n:
        rec = _record_at(data, pos)
        if rec is None:
            if pos + 9 > n or _looks_truncated(data, pos):
                tail = n - pos
                break
            # damaged record: move on byte by byte to the next record that parses
            pos += 1
            corrupt += 1
            continue
        msg_id, payload, sysid, compid, nxt = rec
        stamp = _STAMP.unpack_from(data, pos)[0]
        pos = nxt
        records += 1
        if msg_id == "unknown":
            unknown += 1
            continue
        groups.setdefault(msg_id, []).append(payload)
        stamps.setdefault(msg_id, []).append(stamp)
        srcs.setdefault(msg_id, []).append(sysid | (compid << 8))

    out: dict[str, dict[str, np.ndarray]] = {}
    for msg_id, payloads in groups.items():
        dtype, fieldnames = _dtype_for(msg_id)
        size = dtype.itemsize
        buf = b"".join(p[:size].ljust(size, b"\0") for p in payloads)
        arr = np.frombuffer(buf, dtype=dtype)
        cols: dict[str, np.ndarray] = {}
        for name in fieldnames:
            col = arr[name]
            if col.dtype.kind == "S":
                col = np.char.decode(col, "latin-1")
            else:
                col = col.astype(col.dtype.newbyteorder("="), copy=True)
            cols[name] = col
        st = np.asarray(stamps[msg_id], dtype=np.uint64)
        cols["_time_s"] = st.astype(np.float64) * 1e-6
        sc = np.asarray(srcs[msg_id], dtype=np.uint16)
        cols["_srcSystem"] = (sc & 0xFF).astype(np.uint8)
        cols["_srcComponent"] = (sc >> 8).astype(np.uint8)
        out[mavlink2.mavlink_map[msg_id].msgname] = cols
    if stats is not None:
        stats.update(records=records, unknown=unknown, corrupt_bytes=corrupt, truncated_tail=tail)
    return out


def _looks_truncated(data: bytes, pos: int) -> bool:
    """True if the record at ``pos`` would run past the end of the data."""
    n = len(data)
    p = pos + 8
    if p >= n:
        return True
    magic = data[p]
    if magic == 0xFD:
        if p + 3 > n:
            return True
        end = p + 12 + data[p + 1] + (13 if data[p + 2] & _SIGNED else 0)
    elif magic == 0xFE:
        if p + 2 > n:
            return True
        end = p + 8 + data[p + 1]
    else:
        return False
    return end > n
