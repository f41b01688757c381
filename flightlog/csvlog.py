"""CSV flight logs: a ``time_s`` column plus canonical signal columns, for any other source.

Format (``docs/logs.md``)::

    # optional comment lines start with '#'
    time_s,stick_roll,stick_pitch,stick_collective,stick_yaw,roll_rad,pitch_rad,yaw_rad,x_I_m,y_I_m,z_I_m
    0.00,0.0,0.0,0.41,0.0,0.001,-0.002,0.0,0.0,0.0,-0.5

- ``time_s``: seconds, increasing (sorted if not; duplicates merged, last wins).
- Signal columns: names from :data:`flightlog.record.SIGNALS`, in its units (sticks normalised:
  roll, pitch, yaw -1..1, collective 0..1). Unknown columns are an error that names them, so a
  typo cannot silently drop a signal.
- An empty cell is "no sample at this time" for that column, so signals at different rates can
  share one file; each signal keeps its own stamps.
"""

from __future__ import annotations

import csv
import io
import os

import numpy as np

from flightlog.record import SIGNALS, FlightRecord, LogFormatError, Signal


def read_csv(path_or_file) -> FlightRecord:
    """Read a CSV log (module docs) into a :class:`FlightRecord`."""
    name = os.fspath(path_or_file) if isinstance(path_or_file, (str, os.PathLike)) else "<csv>"
    try:
        if isinstance(path_or_file, (str, os.PathLike)):
            with open(path_or_file, newline="", encoding="utf-8") as f:
                text = f.read()
        else:
            text = path_or_file.read()
            if isinstance(text, bytes):
                text = text.decode("utf-8")
    except UnicodeDecodeError:
        raise LogFormatError(f"{name}: not UTF-8 text (a CSV log is text)") from None
    except OSError as exc:
        raise LogFormatError(f"cannot read {name}: {exc.strerror or exc}") from None
    rows = [r for r in csv.reader(io.StringIO(text)) if r and not r[0].lstrip().startswith("#")]
    if not rows:
        raise LogFormatError(f"{name}: no header (expected time_s,<signal>,...)")
    header = [h.strip() for h in rows[0]]
    if header[0] != "time_s":
        raise LogFormatError(f"{name}: the first column must be time_s, got {header[0]!r}")
    unknown = [h for h in header[1:] if h not in SIGNALS]
    if unknown:
        raise LogFormatError(f"{name}: unknown column(s) {', '.join(map(repr, unknown))}; signal names are "
                             + ", ".join(SIGNALS))
    if len(set(header)) != len(header):
        raise LogFormatError(f"{name}: repeated column names in the header")
    data = np.full((len(rows) - 1, len(header)), np.nan)
    for i, r in enumerate(rows[1:], start=2):
        if len(r) > len(header):
            raise LogFormatError(f"{name} line {i}: {len(r)} fields, the header has {len(header)}")
        for j, cell in enumerate(r):
            cell = cell.strip()
            if not cell:
                continue
            try:
                data[i - 2, j] = float(cell)
            except ValueError:
                raise LogFormatError(f"{name} line {i}, column {header[j]}: {cell!r} is not a number") from None
    t = data[:, 0]
    if not np.isfinite(t).any():
        raise LogFormatError(f"{name}: no rows with a time")
    rec = FlightRecord(meta={"format": "csv", "path": name, "clock": "time_s column"})
    for j, h in enumerate(header[1:], start=1):
        have = np.isfinite(data[:, j]) & np.isfinite(t)
        rec.add(Signal.from_samples(h, t[have], data[have, j], f"csv.{h}", "csv.time_s"))
    if all(s in rec for s in ("stick_roll", "stick_pitch", "stick_collective", "stick_yaw")):
        rec.meta["input"] = "csv sticks"
    return rec


def write_csv(rec: FlightRecord, path) -> int:
    """Write the record's signals as a CSV log (module docs); returns the number of rows.

    Rows are the union of all stamps; a signal without a sample at a row's time leaves its cell empty,
    so every signal keeps its native stamps through a write and read.
    """
    names = rec.names()
    if not names:
        raise LogFormatError("the record holds no signals to write")
    t_all = np.unique(np.concatenate([rec[n].t_s for n in names]))
    cols = []
    for n in names:
        s = rec[n]
        col = np.full(t_all.size, np.nan)
        col[np.searchsorted(t_all, s.t_s)] = s.values
        cols.append(col)
    try:
        with open(path, "w", newline="", encoding="utf-8") as f:
            f.write(f"# heli-sitl flight log, converted from {rec.meta.get('format')} "
                    f"{rec.meta.get('path') or ''}\n")
            w = csv.writer(f)
            w.writerow(["time_s", *names])
            for i in range(t_all.size):
                w.writerow([repr(float(t_all[i]))] + ["" if not np.isfinite(c[i]) else repr(float(c[i])) for c in cols])
    except OSError as exc:
        raise LogFormatError(f"cannot write {os.fspath(path)}: {exc.strerror or exc}") from None
    return int(t_all.size)
