"""The log layer: every flight-log format into one :class:`FlightRecord`, and onto an analysis grid.

>>> import flightlog
>>> rec = flightlog.read_log("flight.tlog")             # or .bin / .log (DataFlash), .ulg, .csv   # doctest: +SKIP
>>> grid = flightlog.to_grid(rec, ["stick_roll", "roll_rad"], dt_s=0.02)                      # doctest: +SKIP

Formats (``docs/logs.md`` lists the signals taken from each):

- tlog: this vehicle's, or one QGroundControl / MAVProxy recorded (:mod:`flightlog.mavlink`);
- ArduPilot DataFlash, binary ``.bin`` and text ``.log``, through pymavlink's DFReader (:mod:`flightlog.dataflash`);
- PX4 ULog through pyulog (:mod:`flightlog.ulog`);
- CSV with a ``time_s`` column and canonical signal names (:mod:`flightlog.csvlog`).

This package depends on :mod:`sitl` (the stick mapping) and on nothing above it.
"""

from __future__ import annotations

import os

from flightlog.channels import PRESETS, Calibration, ChannelMap, parse_channels
from flightlog.grid import Grid, to_grid
from flightlog.record import SIGNALS, FlightRecord, LogFormatError, Signal, read_head

__all__ = ["FORMATS", "PRESETS", "SIGNALS", "Calibration", "ChannelMap", "FlightRecord", "Grid", "LogFormatError",
           "Signal", "detect_format", "parse_channels", "read_log", "to_grid"]

FORMATS = ("tlog", "dataflash", "ulog", "csv")
_ULOG_MAGIC = b"ULog\x01\x12\x35"
_DF_MAGIC = b"\xa3\x95"


def detect_format(path) -> str:
    """The format of a log file, from its first bytes (the extension only breaks ties)."""
    head = read_head(path, 64)
    ext = os.path.splitext(os.fspath(path))[1].lower()
    if head.startswith(_ULOG_MAGIC):
        return "ulog"
    if head.startswith(_DF_MAGIC):
        return "dataflash"
    if head.startswith(b"FMT,") or (ext == ".log" and b"FMT" in head):
        return "dataflash"
    if len(head) > 8 and head[8] in (0xFD, 0xFE) and ext not in (".csv",):
        return "tlog"
    if ext == ".csv" or head.lstrip().lower().startswith(b"time_s") or head.lstrip().startswith(b"#"):
        return "csv"
    # the first bytes are no format's: the extension says what the user thinks it is, and that reader names
    # what is wrong with it
    by_ext = {".tlog": "tlog", ".bin": "dataflash", ".ulg": "ulog"}
    if ext in by_ext:
        return by_ext[ext]
    raise LogFormatError(f"{os.fspath(path)}: not a log this tool reads (tlog, DataFlash .bin/.log, ULog .ulg, "
                         "or CSV with a time_s column)")


def read_log(path_or_log, fmt: str | None = None, *, sysid=None, input=None, channels=None,
             params=None) -> FlightRecord:
    """Read any supported log into a :class:`FlightRecord`.

    Parameters
    ----------
    path_or_log : path, or dict
        A log file, or an already-read tlog dict (``{message: {field: ndarray}}``), or a record (returned as is).
    fmt : str, optional
        One of :data:`FORMATS`; default: detected from the file.
    sysid : int, optional
        The vehicle (tlogs with several systems).
    input : str, optional
        The stick source (tlog: a message name, :data:`flightlog.mavlink.INPUT_ORDER`; DataFlash: ``RCIN`` or
        ``RCOU``; ULog: ``input_rc``, ``manual_control_setpoint`` or ``actuator_outputs``).
    channels : str or ChannelMap, optional
        ``"R,P,C,Y"`` or a preset (:data:`PRESETS`); default: the log's own map where it has one, else
        the model's ``[sticks]`` channels.
    params : sitl.params.Params, optional
        The model's parameters (the default channel map).
    """
    if isinstance(path_or_log, FlightRecord):
        return path_or_log
    chmap = parse_channels(channels)
    if isinstance(path_or_log, dict):
        from flightlog.mavlink import from_messages  # start-up time: only the reader of the log's format

        return from_messages(path_or_log, sysid=sysid, input=input, channels=chmap, params=params)
    fmt = fmt or detect_format(path_or_log)
    if fmt == "tlog":
        from flightlog.mavlink import from_messages  # start-up time: only the reader of the log's format
        from flightlog.tlog import read_tlog  # start-up time: only the reader of the log's format

        log = read_tlog(path_or_log)
        if not log:
            raise LogFormatError(f"{os.fspath(path_or_log)}: not a MAVLink tlog (no valid MAVLink packets found)")
        return from_messages(log, sysid=sysid, input=input, channels=chmap, params=params, path=path_or_log)
    if fmt == "dataflash":
        from flightlog.dataflash import read_dataflash  # start-up time: only the reader of the log's format

        return read_dataflash(path_or_log, input=input, channels=chmap, params=params)
    if fmt == "ulog":
        from flightlog.ulog import read_ulog  # start-up time: only the reader of the log's format

        return read_ulog(path_or_log, input=input, channels=chmap, params=params)
    if fmt == "csv":
        from flightlog.csvlog import read_csv  # start-up time: only the reader of the log's format

        return read_csv(path_or_log)
    raise LogFormatError(f"unknown log format {fmt!r}; one of {', '.join(FORMATS)}")
