# ergosearch search set-up: scenario 1 of Lanca et al., "Ergodic exploration of dynamic
# distribution" (synthetic lid-driven cavity flow). Every key is documented with its unit
# and default in docs/case-format.md. Lengths in metres, times in seconds.
name: cavity
domain:
  kind: rectangle
  size: [1.0, 1.0]
  origin: [0.0, 0.0]
  obstacles:
    - [[0.7, 0.2], [0.8, 0.2], [0.8, 0.6], [0.7, 0.6]]
mesh:
  fvm_cell_size: 0.004     # 250 x 250 cells minus the obstacle: 60 000 cells
  fem_size: 0.0105         # about 10k FEM nodes
flow:
  kind: simplefoam         # the paper's: simpleFoam k-omega SST, lid 2e-2 m/s (+x), nu 1e-6, no slip on walls and
                           # obstacle, computed by real OpenFOAM (simplefoam_U.SOURCE.md); `cavity` is a Stokes flow
  mean_speed: 3.0e-4       # scaled to this: lambda = v / mean|w| = 0.015 / 3e-4 = 50
  scale: 1.0
leeway:                    # wind drift of the objects (Leeway model); off in the paper's scenarios
  object: null             # e.g. PIW-1 (person in the water), LIFE-RAFT-DB-10; `ergosearch leeway` lists them
  wind: null               # [east, north] m/s, or a CF-netCDF wind file:
  wind_file: null
  jibe_probability: 0.04   # per hour
  classes: 3               # m as members: crosswind slopes x 3 x 3 classes of the downwind and crosswind errors
transport:
  D: null                           # no drift uncertainty in scenario 1 (null: from drift_error, else 0)
  substeps: null                    # the scheme's own: weno5 as its Courant limit needs, linear 10 (the paper's dt/10)
targets:
  count: 1000
  seed: 1
  sigma: 0.0
  coordinates: xy
  areas:                   # five areas: two normal (upper), three uniform
    - {kind: gaussian, weight: 1, centre: [0.2, 0.8], sigma: [0.05, 0.05], radius: 0.12}
    - {kind: gaussian, weight: 1, centre: [0.55, 0.82], sigma: [0.07, 0.04], radius: 0.0}
    - {kind: uniform, weight: 1, polygon: [[0.08, 0.1], [0.3, 0.1], [0.3, 0.25], [0.08, 0.25]]}
    - {kind: uniform, weight: 1, centre: [0.45, 0.42], radius: 0.07}
    - {kind: uniform, weight: 1, polygon: [[0.85, 0.1], [0.95, 0.1], [0.9, 0.45]]}
agents:
  count: 3
  speed: 0.015
  min_turn_radius: 0.01
  clearance: 0.01
  start: [[0.4, 0.1, 90.0], [0.5, 0.1, 90.0], [0.6, 0.1, 90.0]]
  sensor: {kind: gaussian, mu: 0.8, sigma: 0.015, radius: 0.015}
control:
  dt: 0.2
  alpha: 0.05
  duration: 900.0
  method: dynamic
  projection: nearest
  write_interval: 50.0
mission:
  delay: 0.0
  flights: 1
  endurance: 0.0
  break: 0.0
  base: null
  return_to_base: false
