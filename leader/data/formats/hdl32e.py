"""Velodyne HDL-32E constants shared by the NCLT and Oxford formats and the synthetic sensor.

32 lasers from -30.67 to +10.67 degrees in 4/3-degree steps (exact values (-92 + 4 k) / 3 deg),
2 mm range resolution, range up to 100 m, about 2170 azimuth columns per revolution at 10 Hz.
Elevations here are true elevations: positive above the horizontal plane of the sensor.

Timing (the sensor manual): the 32 lasers of a firing sequence fire one after the other in laser
id order, 1.152 us apart, and a firing sequence (one azimuth column, one packet block) takes
46.08 us; the head keeps turning meanwhile, so laser k sits k * 1.152 us of rotation after the
column's azimuth (0.13 deg for the last laser at 10 Hz).
"""

from __future__ import annotations

import numpy as np

N_LASERS = 32
#: Elevations sorted ascending, degrees: -30.667, -29.333, ..., +10.667.
ELEVATIONS_DEG_SORTED = (-92.0 + 4.0 * np.arange(N_LASERS)) / 3.0
#: Elevation of each laser id in firing order: even ids sweep -30.67..-10.67, odd ids -9.33..+10.67.
ELEVATIONS_DEG_BY_LASER_ID = np.empty(N_LASERS)
ELEVATIONS_DEG_BY_LASER_ID[0::2] = ELEVATIONS_DEG_SORTED[:16]
ELEVATIONS_DEG_BY_LASER_ID[1::2] = ELEVATIONS_DEG_SORTED[16:]
ELEVATIONS_DEG_SORTED.setflags(write=False)
ELEVATIONS_DEG_BY_LASER_ID.setflags(write=False)

RANGE_RESOLUTION_M = 0.002
MIN_RANGE_M = 1.0
MAX_RANGE_M = 100.0
#: Height of the firing centre above the sensor base (Oxford SDK point model).
BASE_TO_FIRE_HEIGHT_M = 0.090805
SCAN_RATE_HZ = 10.0
COLUMNS_PER_REVOLUTION = 2170
LASER_FIRING_INTERVAL_S = 1.152e-6
FIRING_SEQUENCE_S = 46.08e-6
#: Firing time of each laser id after the start of its firing sequence, seconds.
FIRING_OFFSETS_S_BY_LASER_ID = np.arange(N_LASERS) * LASER_FIRING_INTERVAL_S
FIRING_OFFSETS_S_BY_LASER_ID.setflags(write=False)
