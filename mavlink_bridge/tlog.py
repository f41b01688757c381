"""Telemetry logs (.tlog): the vehicle's writer (the reader is :mod:`flightlog.tlog`).

A tlog is a sequence of records, each an 8-byte big-endian count of
microseconds followed by one raw MAVLink packet (v1 or v2, signed or not). pymavlink's ``mavutil``
and ``mavlogdump.py`` read it, and so does the log layer's ``flightlog.tlog.read_tlog``.

The writer keeps records in memory and writes them with one ``write`` call at
most ``flush_interval_s`` apart (wall clock) and on :meth:`TlogWriter.close`,
so a process killed with SIGKILL leaves a log that is complete up to its last
flush, with at worst one truncated record at its end (which the reader drops).
When to flush does not change what is written: two runs with the same seed
give byte-identical files.
"""

from __future__ import annotations

import os
import struct
import time
from typing import BinaryIO

from sitl.errors import HeliSitlError

#: The fixed epoch of the stamps in tlogs the simulator writes, in us since
#: 1970-01-01: zero, so a stamp *is* the simulation time (mavlogdump shows dates
#: in January 1970). SYSTEM_TIME carries a plausible date instead
#: (:data:`mavlink_bridge.vehicle.UNIX_EPOCH_US` + simulation time).
TLOG_EPOCH_US = 0

_STAMP = struct.Struct(">Q")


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
