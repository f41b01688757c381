"""One simulated flight with a known truth (the 120 s roll-stand flight of the identification targets),
written in every format and read back through the real readers: the vehicle's own tlog; the log
layer's canonical tlog and CSV; a DataFlash .bin and its text .log (read through pymavlink's DFReader),
with the sticks on other channels, an RCMAP and a reversed, offset calibration in PARM; a ULog (read
through pyulog) with PX4's RC_MAP and RCn_* parameters. The identified I_xx agrees across formats
within its std and with the truth to the issue's target (10 %)."""

from __future__ import annotations

import pytest
from dataflash_writer import dataflash_messages, dataflash_params, write_dataflash
from ulog_writer import ulog_params, ulog_topics, write_ulog

import flightlog
from flightlog.convert import write_tlog
from flightlog.csvlog import write_csv
from sysid.identify import identify_log

I_XX = "body.I_xx_kg_m2"
CHANNELS = (2, 1, 3, 4)  # roll on channel 2, pitch on 1
CAL = {"roll": (1100.0, 1520.0, 1900.0, True), "collective": (1050.0, 1500.0, 1950.0, False)}


@pytest.fixture(scope="module")
def written(stand_log, tmp_path_factory):
    path, params = stand_log("roll_default", "roll", {})
    rec = flightlog.read_log(path, params=params)
    d = tmp_path_factory.mktemp("formats")
    files = {"vehicle tlog": path}
    write_tlog(rec, d / "canonical.tlog")
    files["canonical tlog"] = d / "canonical.tlog"
    write_csv(rec, d / "flight.csv")
    files["csv"] = d / "flight.csv"
    msgs = dataflash_messages(rec, channels=CHANNELS, cal=CAL)
    write_dataflash(d / "flight.bin", msgs, dataflash_params(channels=CHANNELS, cal=CAL))
    write_dataflash(d / "flight.log", msgs, dataflash_params(channels=CHANNELS, cal=CAL), text=True)
    files["dataflash bin"], files["dataflash text"] = d / "flight.bin", d / "flight.log"
    write_ulog(d / "flight.ulg", ulog_topics(rec, channels=CHANNELS, cal=CAL), ulog_params(channels=CHANNELS, cal=CAL))
    files["ulog"] = d / "flight.ulg"
    return files, params


def test_every_format_identifies_the_same_helicopter(written):
    files, params = written
    res = {}
    for name, f in files.items():
        r = identify_log(f, axis="roll", params=params).axes["roll"].record
        res[name] = r["parameters"][I_XX]
        assert r["data"]["record"]["format"] == {"vehicle tlog": "tlog", "canonical tlog": "tlog", "csv": "csv",
                                                 "dataflash bin": "dataflash", "dataflash text": "dataflash",
                                                 "ulog": "ulog"}[name]
    ref = res["vehicle tlog"]
    truth = params[I_XX]
    for name, est in res.items():
        assert est["mean"] is not None, (name, est)
        assert abs(est["mean"] - ref["mean"]) < ref["std"], (name, est, ref)
        assert abs(est["mean"] / truth - 1) < 0.10, (name, est)
        assert abs(est["mean"] - truth) < 3 * est["std"], (name, est)
    # the channel map came from the logs' own RCMAP / RC_MAP, the calibration from PARM / RCn_*
    for name in ("dataflash bin", "ulog"):
        rec = flightlog.read_log(files[name])
        assert rec.meta["channels"]["roll"] == 2 and rec.meta["channels"]["pitch"] == 1
        assert rec.meta["calibration"]["roll"]["reversed"] is True
