# SPDX-License-Identifier: GPL-3.0-or-later
"""Generate tests/data/opendrift/leeway_piw1.nc with the real OpenDrift Leeway model.

This script is NOT part of the ergosearch package and is not imported by the
test suite. It documents (and can regenerate) a reference output file of
OpenDrift's Leeway model, used as test data.

Run it with a Python that has OpenDrift installed, e.g.:

    python3 -m venv /tmp/odenv && /tmp/odenv/bin/pip install opendrift
    /tmp/odenv/bin/python tests/data/opendrift/make_leeway_file.py

Generated with OpenDrift 1.14.12 from PyPI (opendrift.__version__ reports
"1.14.11"), numpy 2.4.6, Python 3.11.7.

Settings (all recorded here, see also leeway_piw1.SOURCE.md):
  * model: opendrift.models.leeway.Leeway, no readers at all
  * constant forcing via fallback values:
      x_sea_water_velocity = 0.1 m/s (towards east)
      y_sea_water_velocity = 0.0 m/s
      x_wind = 0.0 m/s, y_wind = 10.0 m/s (wind blowing TOWARDS north,
      i.e. a southerly wind; downwind = north)
      land_binary_mask = 0 (everywhere sea), auto landmask off,
      seed:ocean_only = False (no GSHHG landmask lookup at seeding)
  * extra randomness off: drift:current_uncertainty = 0,
    drift:current_uncertainty_uniform = 0, drift:wind_uncertainty = 0,
    processes:capsizing = False, drift:stokes_drift = False.
    (Leeway has no horizontal diffusivity in this version: it does not list
    horizontal_diffusivity among its required variables.)
  * jibing kept at the default seed:jibe_probability = 0.04 per hour
  * seeding: 2000 elements, object type PIW-1 "Person-in-water (PIW),
    unknown state (mean values)", lon 14.33, lat 44.64, radius 0 m,
    time 2026-07-14T00:00:00 UTC
  * run: 6 h, time step 10 min, output time step 1 h, Euler advection
  * random seed: numpy.random.seed(20260714) right before seeding
    (Leeway draws its coefficient perturbations and jibing with the
    global numpy RNG)
"""

import os
from datetime import datetime, timedelta

import numpy as np
from opendrift.models.leeway import Leeway

HERE = os.path.dirname(os.path.abspath(__file__))
OUTFILE = os.path.join(HERE, "leeway_piw1.nc")

RANDOM_SEED = 20260714
NUMBER = 2000
LON0, LAT0 = 14.33, 44.64
START = datetime(2026, 7, 14, 0, 0, 0)  # UTC (OpenDrift uses naive UTC)
DURATION = timedelta(hours=6)
TIME_STEP = timedelta(minutes=10)
TIME_STEP_OUTPUT = timedelta(hours=1)
OBJECT_TYPE = "Person-in-water (PIW), unknown state (mean values)"  # PIW-1


def main():
    if os.path.exists(OUTFILE):
        os.remove(OUTFILE)

    o = Leeway(loglevel=20)

    # Constant forcing, no readers.
    o.set_config("environment:fallback:x_sea_water_velocity", 0.1)
    o.set_config("environment:fallback:y_sea_water_velocity", 0.0)
    o.set_config("environment:fallback:x_wind", 0.0)
    o.set_config("environment:fallback:y_wind", 10.0)

    # No land.
    o.set_config("general:use_auto_landmask", False)
    o.set_config("environment:fallback:land_binary_mask", 0)
    # Do not consult the global (GSHHG) landmask at seed time either
    # (otherwise OpenDrift builds a temporary landmask reader to move
    # elements seeded on land into the ocean).
    o.set_config("seed:ocean_only", False)

    # No randomness beyond the Leeway coefficients and jibing.
    o.set_config("drift:current_uncertainty", 0)
    o.set_config("drift:current_uncertainty_uniform", 0)
    o.set_config("drift:wind_uncertainty", 0)
    o.set_config("processes:capsizing", False)
    o.set_config("drift:stokes_drift", False)
    o.set_config("drift:advection_scheme", "euler")
    # jibing: default 0.04 per hour, set explicitly for the record
    o.set_config("seed:jibe_probability", 0.04)

    o.set_config("seed:object_type", OBJECT_TYPE)

    np.random.seed(RANDOM_SEED)
    o.seed_elements(lon=LON0, lat=LAT0, radius=0, number=NUMBER, time=START,
                    object_type=None)

    o.run(duration=DURATION, time_step=TIME_STEP,
          time_step_output=TIME_STEP_OUTPUT, outfile=OUTFILE)
    print(o)
    print("wrote", OUTFILE, os.path.getsize(OUTFILE), "bytes")


if __name__ == "__main__":
    main()
