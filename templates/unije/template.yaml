# ergosearch search set-up: scenario 2 of Lanca et al., "Ergodic exploration of dynamic
# distribution": the Unije Channel between the islands of Unije and Losinj (Adriatic Sea).
# Every key is documented with its unit and default in docs/case-format.md.
name: unije
domain:
  kind: geojson
  coastline: coastline.geojson      # GSHHG full resolution (see coastline.SOURCE.md)
  bbox: [14.27, 44.57, 14.38, 44.70]
  crs: EPSG:32633                   # UTM zone 33N
mesh:
  fvm_cell_size: 40.0               # about 60k finite-volume cells
  fem_size: 113.0                   # about 9.4k FEM nodes, 18.3k triangles
flow:
  kind: channel                     # potential flow through the channel, tangent to the coast
  speed: 0.15                       # mean far-field speed, m/s
  max_speed: 0.4                    # cap on cell speeds, m/s
  heading_start: 150.0              # flows toward SSE at the loss of the targets ...
  heading_end: 300.0                # ... turning to WNW by the end (deg clockwise from north)
  speed_variation: 0.3
  duration: 21600.0                 # 6 h of snapshots
  snapshot_interval: 1800.0
  scale: 1.0
leeway:                    # wind drift of the objects (Leeway model); off in the paper's scenarios
  object: null             # e.g. PIW-1 (person in the water), LIFE-RAFT-DB-10; `ergosearch leeway` lists them
  wind: null               # [east, north] m/s, or a CF-netCDF wind file:
  wind_file: null
  jibe_probability: 0.04   # per hour
  classes: 3               # m as members: crosswind slopes x 3 x 3 classes of the downwind and crosswind errors
transport:
  drift_error: {e: 330.0, t: 10800.0}   # 330 m after 3 h: D = e^2 / (2 t) = 5.04 m^2/s
  D: null
  substeps: null                    # the scheme's own: weno5 as its Courant limit needs, linear 10 (the paper's dt/10)
targets:
  count: 1000
  seed: 1
  sigma: 5.4772                     # m per control step of 3 s (about 330 m after 3 h)
  coordinates: lonlat
  areas:                            # people and debris from a boat lost at night, spread by the time
    # they were missed: a main group, a second one 4 km south-west, a uniform patch 6 km south-east
    # (the layout the template first shipped; fixed before any result of the scenario suite was seen)
    - {kind: gaussian, weight: 3, centre: [14.318, 44.655], sigma: [150.0, 150.0], radius: 0.0}
    - {kind: gaussian, weight: 1, centre: [14.300, 44.625], sigma: [250.0, 120.0], radius: 0.0}
    - {kind: uniform, weight: 1, polygon: [[14.330, 44.600], [14.345, 44.600], [14.345, 44.612], [14.330, 44.612]]}
agents:
  count: 5
  speed: 10.0
  min_turn_radius: 100.0
  clearance: 50.0
  start: null                       # take-off from the base
  sensor: {kind: camera, mu: 0.75, width: 160.0, length: 90.0}
control:
  dt: 3.0
  alpha: 1.0e+5
  duration: 21300.0                 # 3 h delay + 6 flights of 25 min + 5 breaks of 5 min
  method: dynamic
  projection: nearest
  write_interval: 300.0
mission:
  delay: 10800.0
  flights: 6
  endurance: 1500.0
  break: 300.0
  base: [14.3585, 44.640]            # on the west coast of Losinj, across the channel from Unije
  return_to_base: false
