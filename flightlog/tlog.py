"""The tlog reader: a ground station's or this vehicle's .tlog into ``{message: {field: ndarray}}``.

A tlog is a sequence of records, each an 8-byte big-endian count of microseconds
(the recorder's clock: simulation time for this vehicle's logs, epoch time for
QGroundControl's and MAVProxy's) followed by one raw MAVLink packet (v1 or v2,
signed or not). :func:`read_tlog` decodes every packet whose CRC checks with
numpy, one array per field, at tens of MB/s; pymavlink's ``mavutil`` reads the
same files (the tests compare the two). :func:`flightlog.mavlink.from_messages`
turns the result into a :class:`flightlog.record.FlightRecord`.
"""

from __future__ import annotations

import io
import os
import struct

import numpy as np
from pymavlink.dialects.v20 import common as mavlink2

from flightlog.record import LogFormatError

_STAMP = struct.Struct(">Q")
_SIGNED = 0x01


class TlogError(LogFormatError):
    """A tlog cannot be read (missing file, not a tlog)."""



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
