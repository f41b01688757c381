"""The tlog reader: a ground station's or this vehicle's .tlog into ``{message: {field: ndarray}}``.

A tlog is a sequence of records, each an 8-byte big-endian count of microseconds
(the recorder's clock: simulation time for this vehicle's logs, epoch time for
QGroundControl's and MAVProxy's) followed by one raw MAVLink packet (v1 or v2,
signed or not). :func:`read_tlog` finds the records and checks their CRCs
(CRC-16/MCRF4XX with the message's crc_extra) in one compiled (numba) walk, then
decodes each message's packets at once with numpy, one array per field, at tens
of MB/s; pymavlink's ``mavutil`` reads the same files (the tests compare the two).
:func:`flightlog.mavlink.from_messages` turns the result into a :class:`flightlog.record.FlightRecord`.
"""

from __future__ import annotations

import io
import os

import numpy as np
from numba import njit
from pymavlink.dialects.v20 import common as mavlink2

from flightlog.record import LogFormatError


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
    for name, (n, code) in zip(names, tokens, strict=True):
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


#: Length of the crc_extra table: message ids at or above it are not in the dialect.
_N_IDS = max(mavlink2.mavlink_map) + 1


def _crc_extra_table() -> np.ndarray:
    """crc_extra of each message id of the dialect (index: id), -1 where the id is unknown."""
    table = np.full(_N_IDS, -1, np.int16)
    for msg_id, cls in mavlink2.mavlink_map.items():
        table[msg_id] = cls.crc_extra
    return table


_CRC_EXTRA = _crc_extra_table()


def _mcrf4xx_table() -> np.ndarray:
    """The byte table of CRC-16/MCRF4XX (X.25 as MAVLink uses it: reflected 0x1021, init 0xFFFF)."""
    table = np.zeros(256, np.uint16)
    for b in range(256):
        crc = b
        for _ in range(8):
            crc = (crc >> 1) ^ 0x8408 if crc & 1 else crc >> 1
        table[b] = crc
    return table


_CRC_TABLE = _mcrf4xx_table()


@njit(cache=True)
def _crc_ok(data, start, stop, crc_extra, table):
    """CRC of ``data[start:stop]`` plus ``crc_extra`` equals the little-endian CRC at ``stop``."""
    crc = 0xFFFF
    for i in range(start, stop):
        crc = (crc >> 8) ^ table[(crc ^ data[i]) & 0xFF]
    crc = (crc >> 8) ^ table[(crc ^ crc_extra) & 0xFF]
    return crc == (np.int64(data[stop]) | (np.int64(data[stop + 1]) << 8))


@njit(cache=True)
def _scan(data, crc_extra, table):
    """Walk the records of a tlog: the boundaries, ids, sources and stamps of the valid packets.

    A record that does not parse (bad magic, bad CRC of a known message) is skipped byte by
    byte to the next that does; while so resynchronising, only a known message with a good CRC
    counts (an unknown id cannot be checked, and taken on trust its length would swallow the
    good records after it). An incomplete last record ends the walk. Returns (start of
    the payload, payload length, message id (-1: not in the dialect), system, component, stamp
    (us) of each record, then the counts of corrupt and truncated-tail bytes).
    """
    n = data.size
    cap = n // 16 + 1  # the shortest record: 8-byte stamp + v1 packet with no payload
    pstart = np.empty(cap, np.int64)
    plens = np.empty(cap, np.int32)
    ids = np.empty(cap, np.int32)
    sysids = np.empty(cap, np.uint8)
    compids = np.empty(cap, np.uint8)
    stamps = np.empty(cap, np.uint64)
    n_ids = crc_extra.size
    k = 0
    corrupt = 0
    tail = 0
    pos = 0
    plen = np.int64(0)
    hdr = 0
    msg_id = np.int64(0)
    sysid = compid = np.uint8(0)
    resync = False
    while pos < n:
        ok = False
        p = pos + 8
        end = 0
        if pos + 9 <= n:
            magic = data[p]
            if magic == 0xFD:
                if p + 10 <= n:
                    plen = np.int64(data[p + 1])
                    sysid, compid = data[p + 5], data[p + 6]
                    msg_id = np.int64(data[p + 7]) | (np.int64(data[p + 8]) << 8) | (np.int64(data[p + 9]) << 16)
                    hdr = 10
                    end = p + hdr + plen + 2 + (13 if data[p + 2] & 0x01 else 0)
                    ok = end <= n
            elif magic == 0xFE:
                if p + 6 <= n:
                    plen = np.int64(data[p + 1])
                    sysid, compid, msg_id = data[p + 3], data[p + 4], np.int64(data[p + 5])
                    hdr = 6
                    end = p + hdr + plen + 2
                    ok = end <= n
            if ok:
                extra = crc_extra[msg_id] if msg_id < n_ids else -1
                if extra >= 0:
                    ok = _crc_ok(data, p + 1, p + hdr + plen, extra, table)
                elif resync:
                    ok = False  # nothing to check it by: a magic byte inside damaged data, most likely
                else:
                    msg_id = -1
        if not ok:
            if pos + 9 > n or _looks_truncated(data, pos):
                tail = n - pos
                break
            pos += 1
            corrupt += 1
            resync = True
            continue
        resync = False
        stamp = np.uint64(0)
        for i in range(8):
            stamp = (stamp << np.uint64(8)) | np.uint64(data[pos + i])
        pstart[k] = p + hdr
        plens[k] = plen
        ids[k] = msg_id
        sysids[k] = sysid
        compids[k] = compid
        stamps[k] = stamp
        k += 1
        pos = end
    return pstart[:k], plens[:k], ids[:k], sysids[:k], compids[:k], stamps[:k], corrupt, tail


@njit(cache=True)
def _looks_truncated(data, pos):
    """True if the record at ``pos`` would run past the end of the data."""
    n = data.size
    p = pos + 8
    if p >= n:
        return True
    magic = data[p]
    if magic == 0xFD:
        if p + 3 > n:
            return True
        end = p + 12 + np.int64(data[p + 1]) + (13 if data[p + 2] & 0x01 else 0)
    elif magic == 0xFE:
        if p + 2 > n:
            return True
        end = p + 8 + np.int64(data[p + 1])
    else:
        return False
    return end > n


@njit(cache=True)
def gather_rows(data, starts, plens, size):
    """Payloads as rows of ``size`` bytes: cut to ``size``, zero-extended (MAVLink 2 truncation)."""
    out = np.zeros((starts.size, size), np.uint8)
    for r in range(starts.size):
        m = min(np.int64(plens[r]), size)
        out[r, :m] = data[starts[r]:starts[r] + m]
    return out


def _latin1(col: np.ndarray) -> np.ndarray:
    """``np.char.decode(col, "latin-1")`` of a fixed-width bytes array, without a Python call per item.

    latin-1 maps each byte to the code point of its value, so widening the bytes to UCS-4 is
    the decoding; the width is that of the longest string (trailing NULs dropped), at least 1.
    """
    raw = np.ascontiguousarray(col).view(np.uint8).reshape(col.size, col.dtype.itemsize)
    used = np.flatnonzero(raw.any(axis=0))
    width = int(used[-1]) + 1 if used.size else 1
    wide = np.zeros((col.size, width), np.uint32)
    wide[:, :min(width, raw.shape[1])] = raw[:, :width]
    return wide.view(f"<U{width}").reshape(col.shape)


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

    buf = np.frombuffer(data, np.uint8)
    pstart, plens, ids, sysids, compids, stamps, corrupt, tail = _scan(buf, _CRC_EXTRA, _CRC_TABLE)
    records = int(ids.size)
    known = ids >= 0
    unknown = records - int(np.count_nonzero(known))
    rows = np.flatnonzero(known)
    key = ids[rows].astype(np.uint16) if _N_IDS <= 1 << 16 else ids[rows]  # 16-bit keys: a radix sort
    order = rows[np.argsort(key, kind="stable")]
    sorted_ids = ids[order]
    cuts = np.flatnonzero(np.diff(sorted_ids)) + 1
    bounds = np.concatenate(([0], cuts, [order.size]))
    # messages in the order of their first appearance in the log (as a record-by-record read gives)
    groups = sorted((order[bounds[g]], bounds[g], bounds[g + 1]) for g in range(bounds.size - 1) if order.size)

    out: dict[str, dict[str, np.ndarray]] = {}
    for _, lo, hi in groups:
        sel = order[lo:hi]
        msg_id = int(ids[sel[0]])
        dtype, fieldnames = _dtype_for(msg_id)
        arr = gather_rows(buf, pstart[sel], plens[sel], dtype.itemsize).view(dtype).reshape(-1)
        cols: dict[str, np.ndarray] = {}
        for name in fieldnames:
            col = arr[name]
            if col.dtype.kind == "S":
                col = _latin1(col)
            else:
                col = col.astype(col.dtype.newbyteorder("="), copy=True)
            cols[name] = col
        cols["_time_s"] = stamps[sel].astype(np.float64) * 1e-6
        cols["_srcSystem"] = sysids[sel]
        cols["_srcComponent"] = compids[sel]
        out[mavlink2.mavlink_map[msg_id].msgname] = cols
    if stats is not None:
        stats.update(records=records, unknown=unknown, corrupt_bytes=corrupt, truncated_tail=tail)
    return out


def tlog_records(buf: bytes) -> list:
    """(stamp_us, packet bytes) of each record of a well-formed tlog (MAVLink v1 / v2, signed or not), in a
    plain Python loop: for tools that rewrite tlogs (stamps, order); :func:`read_tlog` is the reader."""
    out, ofs = [], 0
    while ofs + 10 <= len(buf):
        stamp = int.from_bytes(buf[ofs:ofs + 8], "big")
        magic, n = buf[ofs + 8], buf[ofs + 9]
        size = 8 + n if magic == 0xFE else 12 + n + (13 if buf[ofs + 10] & 0x01 else 0)
        out.append((stamp, buf[ofs + 8:ofs + 8 + size]))
        ofs += 8 + size
    return out
