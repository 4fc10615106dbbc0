# SPDX-License-Identifier: GPL-3.0-or-later
"""`ergosearch report --html`: one self-contained web page of a geographic run (CASE/report/map.html).

Leaflet (vendored in assets/leaflet, inlined with its images as data URIs) draws, with no network
and no tiles (an optional tile layer is added only with `tiles=`, e.g. an OpenStreetMap URL):

- the land (the domain's box minus its water) and the search box;
- m at the written times as an image overlay with a time slider (the frames share one colour
  scale; land and m < 1e-3 of the largest value are transparent). The images are rendered on a
  grid regular in Web Mercator, the projection Leaflet shows, each pixel taking the m of the cell
  under its centre, so they sit exactly on the map;
- each flight's track as flown up to the time shown (agent, flight, start and end in UTC), the
  base, the targets at the time shown (found, not found, out of the area or stranded, with the time and agent of each find);
- eta and kappa over time, with the slider's time marked and their values at it; once m has left
  the box (`search.boxloss.shows_pos`), POS beside them as the crew's figure, and at each time the
  line that says what eta counts that left.

`window.ergosearch` exposes the map, the layers by name, the frames and `setFrame(k)` (the page's
own controls use it; the browser test drives it).
"""

from __future__ import annotations

import base64
import io
import json
from pathlib import Path

import numpy as np
import pyproj
import shapely
from matplotlib import colormaps
from matplotlib.image import imsave
from scipy.spatial import cKDTree

from ergosearch.case.output import read_start, read_time
from ergosearch.domain.terms import DETECTED
from ergosearch.io.safewrite import atomic_write, check_file
from ergosearch.products.exports import COORD_DECIMALS, clock_text, geographic_case, trajectories
from ergosearch.report.run import Run
from ergosearch.search.boxloss import honest_line, shows_pos

__all__ = ["write_html", "MAX_FRAMES", "ASSETS"]

ASSETS = Path(__file__).with_name("assets") / "leaflet"
MAX_FRAMES = 60      # written times shown at most (evenly chosen, the first and last always)
IMAGE_WIDTH = 520    # px of an m frame
DECADES = 3          # the colour scale of m: log, this many decades below the largest value


def _data_uri(path: Path, mime: str) -> str:
    return f"data:{mime};base64," + base64.b64encode(path.read_bytes()).decode("ascii")


def _leaflet() -> tuple[str, str]:
    """Leaflet's script and style, the style's images inlined."""
    js = (ASSETS / "leaflet.js").read_text(encoding="utf-8")
    js = "\n".join(line for line in js.splitlines() if not line.startswith("//# sourceMappingURL"))
    css = (ASSETS / "leaflet.css").read_text(encoding="utf-8")
    for img in sorted((ASSETS / "images").glob("*.png")):
        css = css.replace(f"url(images/{img.name})", f"url({_data_uri(img, 'image/png')})")
    return js, css


def _geo(geom, to_lonlat) -> dict:
    """A shapely geometry in the case frame as a GeoJSON geometry in lon/lat."""
    g = shapely.transform(geom, lambda xy: np.round(np.column_stack(to_lonlat(xy[:, 0], xy[:, 1])), COORD_DECIMALS))
    return shapely.geometry.mapping(g)


class _Raster:
    """Pixels regular in Web Mercator over the domain's box; for each, the cell under its centre
    (or -1 on land and outside)."""

    def __init__(self, run: Run, width: int = IMAGE_WIDTH):
        dom = run.domain
        proj = dom.projection
        x0, y0, x1, y1 = dom.outer.bounds
        ring = np.array(dom.outer.exterior.coords)
        lon, lat = proj.to_lonlat(ring[:, 0], ring[:, 1])
        merc = pyproj.Transformer.from_crs("EPSG:4326", "EPSG:3857", always_xy=True)
        inv = pyproj.Transformer.from_crs("EPSG:3857", "EPSG:4326", always_xy=True)
        mx, my = merc.transform(lon, lat)
        X0, X1, Y0, Y1 = float(np.min(mx)), float(np.max(mx)), float(np.min(my)), float(np.max(my))
        height = max(1, int(round(width * (Y1 - Y0) / (X1 - X0))))
        px = X0 + (np.arange(width) + 0.5) * (X1 - X0) / width
        py = Y1 - (np.arange(height) + 0.5) * (Y1 - Y0) / height  # row 0 at the top
        PX, PY = np.meshgrid(px, py)
        plon, plat = inv.transform(PX.ravel(), PY.ravel())
        x, y = proj.to_xy(np.asarray(plon), np.asarray(plat))
        mesh = run.case.mesh
        tree = cKDTree(mesh.cell_centres[:, :2])
        h = float(np.sqrt(np.max(mesh.cell_areas)))
        d, cell = tree.query(np.column_stack([x, y]), distance_upper_bound=h)
        wet = np.isfinite(d) & shapely.contains_xy(dom.water, x, y)
        self.cell = np.where(wet, cell, -1).reshape(height, width)
        wlon, wlat = inv.transform([X0, X1], [Y0, Y1])
        self.bounds = [[float(wlat[0]), float(wlon[0])], [float(wlat[1]), float(wlon[1])]]  # [[S, W], [N, E]]

    def png(self, m: np.ndarray, vmax: float) -> str:
        """A data URI of m (C,) 1/m^2 as a PNG: viridis over the DECADES below vmax (log scale: m spreads
        and thins by orders of magnitude over a search), transparent on land and below them."""
        v = np.zeros(self.cell.shape)
        wet = self.cell >= 0
        v[wet] = m[self.cell[wet]]
        shown = wet & (v > vmax * 10.0 ** -DECADES)
        level = np.zeros(v.shape)
        level[shown] = 1.0 + np.log10(v[shown] / vmax) / DECADES
        rgba = colormaps["viridis"](np.clip(level, 0.0, 1.0))
        rgba[..., 3] = np.where(shown, 0.72, 0.0)
        buf = io.BytesIO()
        imsave(buf, rgba, format="png")
        return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def _frame_times(times: list[float], n: int) -> list[float]:
    if len(times) <= n:
        return list(times)
    pick = np.unique(np.round(np.linspace(0, len(times) - 1, n)).astype(int))
    return [times[k] for k in pick]


def _state(run: Run, t: float):
    """The state written at t (s): a time directory, or the run's start at t = 0 (None if not written)."""
    return read_time(run.path, run.case.mesh, t) if t > 0 else read_start(run.path, run.case.mesh)


def _targets(st, to_lonlat) -> list[list]:
    """[lon, lat, status, detection time or None, agent or None] of every target of a state."""
    if st is None:
        return []
    z = st.arrays
    lon, lat = to_lonlat(z["xy"][:, 0], z["xy"][:, 1])
    out = []
    for i in range(len(lon)):
        s = int(z["status"][i])
        found = s == DETECTED
        out.append([round(float(lon[i]), 6), round(float(lat[i]), 6), s,
                    float(z["t_detect"][i]) if found else None, int(z["agent"][i]) if found else None])
    return out


def page_data(case_path: str | Path, max_frames: int = MAX_FRAMES, progress=None) -> dict:
    """Everything the page shows, as JSON-ready values (lon/lat, s from the loss, UTC texts)."""
    say = progress or (lambda what, done, total: None)
    c = geographic_case(case_path)
    run = Run(c.path)
    dom = run.domain
    to_lonlat = dom.projection.to_lonlat
    # 0/m of a case whose targets are taken later (OpenDrift particles) holds m at that time
    t_start = c.targets_time
    times = _frame_times([t for t in run.times if t >= t_start - 1e-9], max_frames)
    raster = _Raster(run)
    states, fields = [], []
    for k, t in enumerate(times):  # each written state read once: m and the targets
        say("m frames", k, len(times))
        st = _state(run, t)
        states.append(st)
        fields.append(c.m0 if t == 0 else st.m)
    vmax = max(float(np.max(m)) for m in fields) or 1.0
    frames = []
    for k, (t, m, st) in enumerate(zip(times, fields, states)):
        say("images", k, len(times))
        eta, pos, out = (run.metric_at(name, t) for name in ("eta", "detected", "outflow"))
        frames.append({"t": float(t), "clock": clock_text(float(t), c.epoch), "png": raster.png(m, vmax),
                       "mass": float(np.dot(m, c.mesh.cell_areas)), "targets": _targets(st, to_lonlat),
                       "eta": eta, "kappa": run.metric_at("kappa", t), "pos": pos, "outflow": out,
                       "crew": honest_line(eta, pos, out)})
    land = shapely.difference(dom.outer, dom.water)
    base = run.base
    met = run.metrics
    step = max(1, len(met["time"]) // 400)  # the eta/kappa curve: at most ~400 points
    return {
        "name": c.settings["name"], "case": str(c.path), "loss_time": c.settings["mission"]["loss_time"],
        "detected": DETECTED, "bounds": raster.bounds, "vmax": vmax, "decades": DECADES, "frames": frames,
        "land": {"type": "Feature", "properties": {"name": "land"}, "geometry": _geo(land, to_lonlat)},
        "box": {"type": "Feature", "properties": {"name": "search box"},
                "geometry": _geo(shapely.LineString(dom.outer.exterior.coords), to_lonlat)},
        "tracks": trajectories(c) if c.layout.agents.is_file() else {"type": "FeatureCollection", "features": []},
        "base": ([float(v[0]) for v in to_lonlat(np.array([base[0]]), np.array([base[1]]))] if base is not None
                 else None),
        "metrics": {"t": met["time"][::step].tolist(), "eta": met["eta"][::step].tolist(),
                    "kappa": met["kappa"][::step].tolist(), "pos": met["detected"][::step].tolist()},
        "pos_shown": shows_pos(float(met["outflow"].max())),  # POS drawn beside eta: m has left the box
    }


def write_html(case_path: str | Path, out: str | Path | None = None, max_frames: int = MAX_FRAMES,
               tiles: str | None = None, progress=None) -> Path:
    """Write the page (default CASE/report/map.html); returns its path. `tiles`: an optional XYZ tile
    URL (the page then needs the network for the background map only)."""
    c = geographic_case(case_path)
    root = c.path if out is None else None  # None: the case that holds `out`, if any
    out = check_file(Path(out) if out is not None else c.layout.report / "map.html", root)
    data = page_data(case_path, max_frames, progress)
    js, css = _leaflet()
    def script_json(v) -> str:  # JSON inside <script>: no '<' that could end or open a tag
        return json.dumps(v, separators=(",", ":")).replace("<", "\\u003c")

    # the data go in last, so that nothing inside them can be taken for a placeholder
    page = (_TEMPLATE.replace("/*LEAFLET_CSS*/", css).replace("/*PAGE_CSS*/", _PAGE_CSS)
            .replace("__TITLE__", _escape(f"ergosearch — {data['name']}"))
            .replace("/*PAGE_JS*/", _PAGE_JS))
    head, tail = page.split("/*DATA*/null", 1)
    head = head.replace("/*LEAFLET_JS*/", js)
    tail_a, tail_b = tail.split("/*TILES*/null", 1)
    page = head + script_json(data) + tail_a + script_json(tiles) + tail_b
    return atomic_write(out, lambda p: p.write_text(page, encoding="utf-8"), root)


def _escape(text: str) -> str:
    return text.replace("&", "&amp;").replace("<", "&lt;").replace(">", "&gt;")


_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>__TITLE__</title>
<style>/*LEAFLET_CSS*/</style>
<style>/*PAGE_CSS*/</style>
</head>
<body>
<div id="map"></div>
<div id="panel">
  <div id="title"></div>
  <label for="es-time">time</label>
  <input type="range" id="es-time" min="0" max="0" step="1" value="0">
  <div id="es-clock"></div>
  <div id="es-values"></div>
  <svg id="es-chart" viewBox="0 0 300 110" width="300" height="110" role="img" aria-label="eta and kappa"></svg>
  <div id="es-legend"></div>
</div>
<script>/*LEAFLET_JS*/</script>
<script>
const DATA = /*DATA*/null;
const TILES = /*TILES*/null;
</script>
<script>/*PAGE_JS*/</script>
</body>
</html>
"""

_PAGE_CSS = """
html, body { height: 100%; margin: 0; font: 13px/1.35 system-ui, sans-serif; }
#map { position: absolute; top: 0; bottom: 0; left: 0; right: 320px; background: #dfe9f1; }
#panel { position: absolute; top: 0; bottom: 0; right: 0; width: 308px; padding: 6px; overflow: auto;
         background: #fafafa; border-left: 1px solid #ccc; }
#title { font-weight: 600; margin-bottom: 6px; }
#es-time { width: 100%; }
#es-values, #es-clock { margin: 4px 0; }
.es-key { display: inline-block; width: 10px; height: 10px; margin-right: 4px; border-radius: 5px; }
"""

_PAGE_JS = r"""
(function () {
  const map = L.map('map', {preferCanvas: true, zoomSnap: 0.25});
  map.fitBounds(DATA.bounds);  // a view first: the canvas renderer needs one for the layers below
  const layers = {};
  if (TILES) {
    layers['background map'] = L.tileLayer(TILES, {maxZoom: 18, attribution: 'background: ' + TILES}).addTo(map);
  }
  layers['land'] = L.geoJSON(DATA.land, {style: {color: '#6b6b4f', weight: 1, fillColor: '#cfc9a8', fillOpacity: 1}}).addTo(map);
  layers['search box'] = L.geoJSON(DATA.box, {style: {color: '#333', weight: 1.5, dashArray: '6 4', fill: false}}).addTo(map);
  const first = DATA.frames[0];
  layers['m (probability)'] = L.imageOverlay(first.png, DATA.bounds, {opacity: 1, interactive: false}).addTo(map);
  const palette = ['#1f77b4', '#d62728', '#9467bd', '#ff7f0e', '#17becf', '#e377c2', '#8c564b', '#bcbd22'];
  layers['flights'] = L.layerGroup().addTo(map);
  function drawFlights(t) {  // each flight as flown up to time t, with its times in a popup
    const g = layers['flights'];
    g.clearLayers();
    for (const f of DATA.tracks.features) {
      const p = f.properties, c = f.geometry.coordinates, pts = [];
      for (let i = 0; i < c.length && p.times[i] <= t + 1e-6; i++) pts.push([c[i][1], c[i][0]]);
      if (pts.length < 2) continue;
      g.addLayer(L.polyline(pts, {color: palette[p.agent % palette.length], weight: 2}).bindPopup(
        'UAV ' + (p.agent + 1) + ', flight ' + p.flight + '<br>' + (p.start_time || (p.start + ' s')) + ' to ' +
        (p.end_time || (p.end + ' s'))));
    }
  }
  layers['targets'] = L.layerGroup().addTo(map);
  if (DATA.base) {
    layers['base'] = L.circleMarker([DATA.base[1], DATA.base[0]], {radius: 7, color: '#000', weight: 2,
      fillColor: '#ffd700', fillOpacity: 1}).bindPopup('base').addTo(map);
  }
  L.control.layers(null, layers, {collapsed: false}).addTo(map);
  L.control.scale({imperial: false}).addTo(map);

  const STATUS = ['not found', 'found', 'out of the area', 'stranded'];
  const COLOUR = ['#111111', '#2ca02c', '#9a9a9a', '#b5651d'];
  function drawTargets(fr) {
    const g = layers['targets'];
    g.clearLayers();
    for (const p of fr.targets) {
      const m = L.circleMarker([p[1], p[0]], {radius: p[2] === DATA.detected ? 4 : 2, color: COLOUR[p[2]], weight: 1,
        fillOpacity: 0.9});
      if (p[2] === DATA.detected) m.bindPopup('found at t = ' + p[3] + ' s by UAV ' + (p[4] + 1));
      g.addLayer(m);
    }
  }

  // eta / kappa chart (svg, no library)
  const svg = document.getElementById('es-chart');
  const M = DATA.metrics, W = 300, H = 110, pad = 24;
  const tmax = Math.max(M.t[M.t.length - 1], 1e-9), ymax = Math.max(0.05, ...M.eta, ...M.kappa) * 1.08;
  const X = t => pad + (W - 2 * pad) * t / tmax, Y = v => H - pad - (H - 2 * pad) * v / ymax;
  function line(vals, colour) {
    const pts = M.t.map((t, i) => X(t).toFixed(1) + ',' + Y(vals[i]).toFixed(1)).join(' ');
    const el = document.createElementNS('http://www.w3.org/2000/svg', 'polyline');
    el.setAttribute('points', pts); el.setAttribute('fill', 'none'); el.setAttribute('stroke', colour);
    el.setAttribute('stroke-width', '1.6'); svg.appendChild(el); return el;
  }
  const axis = document.createElementNS('http://www.w3.org/2000/svg', 'path');
  axis.setAttribute('d', `M${pad},${pad} V${H - pad} H${W - pad}`); axis.setAttribute('stroke', '#888');
  axis.setAttribute('fill', 'none'); svg.appendChild(axis);
  line(M.eta, '#1f77b4'); line(M.kappa, '#d62728');
  if (DATA.pos_shown) line(M.pos, '#2ca02c').setAttribute('id', 'es-pos');
  function label(x, y, text, anchor) {
    const el = document.createElementNS('http://www.w3.org/2000/svg', 'text');
    el.setAttribute('x', x); el.setAttribute('y', y); el.setAttribute('font-size', '9');
    el.setAttribute('text-anchor', anchor); el.textContent = text; svg.appendChild(el);
  }
  label(pad - 2, pad + 3, ymax.toFixed(2), 'end'); label(pad - 2, H - pad + 3, '0', 'end');
  label(W - pad, H - 4, (tmax / 3600).toFixed(2) + ' h', 'end'); label(pad, H - 4, '0', 'start');
  const marker = document.createElementNS('http://www.w3.org/2000/svg', 'line');
  marker.setAttribute('y1', pad); marker.setAttribute('y2', H - pad); marker.setAttribute('stroke', '#444');
  marker.setAttribute('stroke-dasharray', '3 2'); svg.appendChild(marker);
  document.getElementById('es-legend').innerHTML =
    '<span class="es-key" style="background:#1f77b4"></span>eta (survey accomplishment) ' +
    '<span class="es-key" style="background:#d62728"></span>kappa (targets found)<br>' +
    (DATA.pos_shown ? '<span class="es-key" style="background:#2ca02c"></span>POS (the share of the probability ' +
      'found: the crew\'s figure; eta counts what left the box as covered)<br>' : '') +
    'm: log scale, ' + DATA.decades + ' decades below ' + DATA.vmax.toPrecision(3) + ' m<sup>-2</sup> ' +
    '(yellow) to purple; land and less are clear<br>' +
    COLOUR.map((c, i) => '<span class="es-key" style="background:' + c + '"></span>' + STATUS[i]).join(' ');
  document.getElementById('title').textContent = DATA.name + (DATA.loss_time ? ' (loss ' + DATA.loss_time + ')' : '');

  const slider = document.getElementById('es-time');
  slider.max = String(DATA.frames.length - 1);
  function setFrame(k) {
    k = Math.max(0, Math.min(DATA.frames.length - 1, k | 0));
    const fr = DATA.frames[k];
    layers['m (probability)'].setUrl(fr.png);
    drawTargets(fr);
    drawFlights(fr.t);
    slider.value = String(k);
    document.getElementById('es-clock').textContent = 't = ' + fr.t + ' s' + (fr.clock ? ' (' + fr.clock + ')' : '');
    document.getElementById('es-values').textContent = (fr.crew ? fr.crew + '; kappa ' + fr.kappa.toFixed(4) :
      'eta ' + fr.eta.toFixed(4) + ', kappa ' + fr.kappa.toFixed(4)) + ', probability in the area ' + fr.mass.toFixed(4);
    marker.setAttribute('x1', X(fr.t)); marker.setAttribute('x2', X(fr.t));
    window.ergosearch.frame = k;
  }
  slider.addEventListener('input', () => setFrame(Number(slider.value)));
  window.ergosearch = {map: map, layers: layers, frames: DATA.frames.map(f => f.t), setFrame: setFrame, frame: 0};
  setFrame(0);
})();
"""
