"""The flat-earth conversion between local NED and latitude / longitude used by the vehicle and the logs.

Spherical earth of the WGS-84 equatorial radius; exact enough over the few hundred metres of a
model-helicopter flight (the error grows with the square of the distance from home).
"""

from __future__ import annotations

import numpy as np

EARTH_RADIUS_M = 6_378_137.0


def geodetic_from_ned(north_m, east_m, lat0_deg, lon0_deg):
    """(lat_deg, lon_deg) of a point ``north_m``, ``east_m`` from (lat0, lon0)."""
    lat = lat0_deg + np.degrees(np.asarray(north_m, float) / EARTH_RADIUS_M)
    lon = lon0_deg + np.degrees(np.asarray(east_m, float) / (EARTH_RADIUS_M * np.cos(np.radians(lat0_deg))))
    return lat, lon


def ned_from_geodetic(lat_deg, lon_deg, lat0_deg, lon0_deg):
    """(north_m, east_m) of (lat, lon) from (lat0, lon0): the inverse of :func:`geodetic_from_ned`."""
    north = np.radians(np.asarray(lat_deg, float) - lat0_deg) * EARTH_RADIUS_M
    east = np.radians(np.asarray(lon_deg, float) - lon0_deg) * EARTH_RADIUS_M * np.cos(np.radians(lat0_deg))
    return north, east
