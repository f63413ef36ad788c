/* skyroute view: the page. It talks only to its own server's JSON API (docs/viewer.md)
   and loads nothing from the network. Pixel cell (row, col) is drawn at Leaflet
   L.CRS.Simple lat = -row, lng = col, so the photo's top-left corner is (0, 0). */
"use strict";

(function () {
  // The λ slider: position 0 is λ = 0; positions 1..61 are 10^-1 .. 10^5, ten per decade.
  const LOG_MIN = -1, LOG_MAX = 5, PER_DECADE = 10;
  const LAST = (LOG_MAX - LOG_MIN) * PER_DECADE + 1;

  function lamAt(pos) {
    if (pos <= 0) return 0;
    return Number(Math.pow(10, LOG_MIN + (pos - 1) / PER_DECADE).toPrecision(2));
  }

  function posOf(lam) {
    if (!(lam > 0)) return 0;
    const p = Math.round((Math.log10(lam) - LOG_MIN) * PER_DECADE) + 1;
    return Math.min(LAST, Math.max(1, p));
  }

  function fmtLam(v) {
    if (v === 0) return "0";
    if (v >= 1000 || v < 1) return v.toExponential(1).replace("e+", "e");
    return String(v);
  }

  const $ = (id) => document.getElementById(id);
  const state = { start: null, goal: null, lam: 1000, risk: "expected", perception: null,
                  snap: false, base: "photo", overlays: [], generation: 0, observed: 0 };
  const layers = {};
  const markers = { start: null, goal: null };
  let info = null, map = null, H = 0, W = 0;
  let routeLine = null, routeHalo = null;
  let inflight = false, pending = null, routesShown = 0;

  function setStatus(s) { document.body.dataset.routeState = s; }

  function latLngOf(cell) { return L.latLng(-(cell[0] + 0.5), cell[1] + 0.5); }

  function cellOf(ll) {
    const r = Math.floor(-ll.lat), c = Math.floor(ll.lng);
    return (r >= 0 && r < H && c >= 0 && c < W) ? [r, c] : null;
  }

  function routeQuery() {
    const p = new URLSearchParams();
    p.set("start", state.start.join(","));
    p.set("goal", state.goal.join(","));
    p.set("lam", String(state.lam));
    p.set("risk", state.risk);
    p.set("perception", state.perception);
    if (state.snap) p.set("snap", "1");
    return p.toString();
  }

  function layerUrl(name) {
    const p = new URLSearchParams();
    if (name !== "photo") p.set("perception", state.perception);
    if (name === "cost") { p.set("risk", state.risk); p.set("lam", String(state.lam)); }
    // every layer but the photo changes with the painted cells: a new URL per generation
    if (name !== "photo" && state.generation) p.set("v", String(state.generation));
    const qs = p.toString();
    return "/api/layers/" + name + ".png" + (qs ? "?" + qs : "");
  }

  // ------------------------------------------------------------------ the URL's #hash

  function readHash() {
    const h = new URLSearchParams(location.hash.slice(1));
    const cell = (s) => {
      const m = /^(\d+),(\d+)$/.exec(s || "");
      return m ? [Number(m[1]), Number(m[2])] : null;
    };
    state.start = cell(h.get("start"));
    state.goal = state.start ? cell(h.get("goal")) : null;
    if (h.has("lam") && Number(h.get("lam")) >= 0) state.lam = Number(h.get("lam"));
    if (info.risks.includes(h.get("risk"))) state.risk = h.get("risk");
    if (info.perceptions.some((p) => p.name === h.get("perception"))) {
      state.perception = h.get("perception");
    }
    state.snap = h.get("snap") === "1";
    const bases = info.layers.filter((l) => l.base).map((l) => l.name);
    const overlays = info.layers.filter((l) => !l.base).map((l) => l.name);
    if (bases.includes(h.get("base"))) state.base = h.get("base");
    state.overlays = (h.get("layers") || "").split(",").filter((n) => overlays.includes(n));
  }

  function writeHash() {
    const p = new URLSearchParams();
    if (state.start) p.set("start", state.start.join(","));
    if (state.goal) p.set("goal", state.goal.join(","));
    p.set("lam", String(state.lam));
    p.set("risk", state.risk);
    p.set("perception", state.perception);
    if (state.snap) p.set("snap", "1");
    if (state.base !== "photo") p.set("base", state.base);
    if (state.overlays.length) p.set("layers", state.overlays.join(","));
    history.replaceState(null, "", "#" + p.toString());
  }

  // ------------------------------------------------------------------ text

  function pct(v) { return (100 * v).toFixed(1) + " %"; }

  function whereText(w) {
    let s = `row ${w.cell[0]}, col ${w.cell[1]}; x ${w.x.toFixed(2)}, y ${w.y.toFixed(2)} ` +
            (w.units === "m" ? "m" : w.units);
    if (w.lon !== null) s += `; lon ${w.lon.toFixed(6)}, lat ${w.lat.toFixed(6)}`;
    return s;
  }

  function showLam() {
    $("lam-value").textContent = state.risk === "cvar" ? "not used by CVaR"
                                                       : fmtLam(state.lam);
    $("lam").disabled = state.risk === "cvar";
  }

  // ------------------------------------------------------------------ markers and route

  function placeMarkers() {
    for (const kind of ["start", "goal"]) {
      const cell = state[kind];
      if (!cell) {
        if (markers[kind]) { markers[kind].remove(); markers[kind] = null; }
        continue;
      }
      if (markers[kind]) { markers[kind].setLatLng(latLngOf(cell)); continue; }
      const m = L.marker(latLngOf(cell), {
        draggable: true, keyboard: false, title: kind,
        icon: L.divIcon({ className: "end " + kind, html: kind === "start" ? "S" : "G",
                          iconSize: [22, 22] }),
      });
      m.on("dragend", () => {
        const c = cellOf(m.getLatLng());
        if (c) state[kind] = c;
        m.setLatLng(latLngOf(state[kind]));
        requestRoute();
      });
      markers[kind] = m.addTo(map);
    }
  }

  function clearRoute() {
    if (routeLine) { routeLine.remove(); routeHalo.remove(); routeLine = routeHalo = null; }
    for (const id of ["r-cost", "r-length", "r-waypoints", "r-uncertain", "r-hidden",
                      "r-start", "r-goal", "r-range"]) {
      $(id).textContent = "–";
    }
    $("notes").textContent = "";
    $("downloads").classList.add("off");
  }

  function showRoute(d, q) {
    const lls = d.cells.map(latLngOf);
    if (!routeLine) {
      routeHalo = L.polyline(lls, { color: "#111", weight: 7, opacity: 0.7,
                                    interactive: false }).addTo(map);
      routeLine = L.polyline(lls, { color: "#ff2d55", weight: 4, interactive: false,
                                    className: "route" }).addTo(map);
    } else {
      routeHalo.setLatLngs(lls);
      routeLine.setLatLngs(lls);
    }
    $("r-cost").textContent = d.cost.toFixed(2);
    $("r-length").textContent = `${d.length_m.toFixed(1)} m (${d.length_px.toFixed(0)} px)`;
    $("r-waypoints").textContent = String(d.waypoints);
    $("r-uncertain").textContent = `${pct(d.uncertain_share)} (U ≥ ${d.uncertain_threshold})`;
    $("r-hidden").textContent = pct(d.hidden_share);
    $("r-start").textContent = whereText(d.start_where);
    $("r-goal").textContent = whereText(d.goal_where);
    $("r-range").textContent = d.cost_range
      ? `${d.cost_range[0].toPrecision(3)} to ${d.cost_range[1].toPrecision(3)}` : "–";
    $("notes").textContent = d.notes.join(" ");
    $("error").textContent = "";
    for (const a of $("downloads").querySelectorAll("a")) {
      a.href = "/api/files/" + a.dataset.name + "?" + q;
    }
    $("downloads").classList.remove("off");
    routesShown += 1;
    document.body.dataset.routes = String(routesShown);
    setStatus("ok");
  }

  function showError(message) {
    clearRoute();
    $("error").textContent = message;
    setStatus("error");
  }

  function updateLayerUrls() {
    for (const [name, layer] of Object.entries(layers)) {
      const url = layerUrl(name);
      if (layer._url !== url) layer.setUrl(url);
    }
  }

  // Only one route question is in flight; moves made meanwhile collapse into the newest.
  function requestRoute() {
    writeHash();
    updateLayerUrls();
    showLam();
    if (!state.start || !state.goal) {
      pending = null;
      clearRoute();
      $("error").textContent = "";
      setStatus("idle");
      return;
    }
    pending = routeQuery();
    if (!inflight) pump();
  }

  async function pump() {
    inflight = true;
    while (pending !== null) {
      const q = pending;
      pending = null;
      setStatus("busy");
      try {
        const resp = await fetch("/api/route?" + q);
        const data = await resp.json();
        if (pending !== null) continue;
        if (resp.ok) showRoute(data, q);
        else showError(data.error || resp.statusText);
      } catch (err) {
        if (pending === null) showError("the viewer's server does not answer (" + err + ")");
      }
    }
    inflight = false;
  }

  // ------------------------------------------------------------------ pointer

  let moveTimer = null, lastCell = null;

  function onMove(e) {
    lastCell = cellOf(e.latlng);
    if (moveTimer) return;
    moveTimer = setTimeout(async () => {
      moveTimer = null;
      const c = lastCell;
      if (!c) { $("cursor").textContent = "–"; return; }
      try {
        const r = await fetch("/api/where?cell=" + c.join(","));
        if (r.ok) $("cursor").textContent = whereText(await r.json());
      } catch (_) { /* the route request reports a dead server */ }
    }, 150);
  }

  // ------------------------------------------------------------------ the brush

  let stroke = null;  // the cells of the stroke being painted (a Map "r,c" -> [r, c])

  function brushOn() { return $("brush").checked; }

  function brushCells(cell) {
    const rad = Number($("brush-size").value), out = [];
    for (let dr = -rad; dr <= rad; dr++) {
      for (let dc = -rad; dc <= rad; dc++) {
        const r = cell[0] + dr, c = cell[1] + dc;
        if (dr * dr + dc * dc <= rad * rad && r >= 0 && r < H && c >= 0 && c < W) {
          out.push([r, c]);
        }
      }
    }
    return out;
  }

  function paintAt(ll) {
    const cell = cellOf(ll);
    if (!cell || !stroke) return;
    for (const c of brushCells(cell)) stroke.set(c.join(","), c);
  }

  function showObserved(d) {
    state.generation = d.generation;
    state.observed = d.observed_cells;
    $("observed-count").textContent = state.observed
      ? `${state.observed} cells painted or observed` : "none painted";
    document.body.dataset.generation = String(state.generation);
  }

  async function post(path, body) {
    const resp = await fetch(path, { method: "POST", body: JSON.stringify(body),
                                     headers: { "Content-Type": "application/json" } });
    const data = await resp.json();
    if (!resp.ok) throw new Error(data.error || resp.statusText);
    return data;
  }

  async function afterObservation(promise) {
    try {
      showObserved(await promise);
      if (state.observed && !map.hasLayer(layers.observed)) layers.observed.addTo(map);
      updateLayerUrls();
      requestRoute();
    } catch (err) {
      $("error").textContent = err.message;
    }
  }

  function endStroke() {
    if (!stroke) return;
    const cells = [...stroke.values()];
    stroke = null;
    if (!cells.length) return;
    const cls = $("brush-class").value;
    afterObservation(post("/api/observe", { cells, classes: cells.map(() => cls) }));
  }

  function onClick(e) {
    if (brushOn()) return;  // a stroke, not a start or goal
    const cell = cellOf(e.latlng);
    if (!cell) return;
    if (!state.start) state.start = cell;
    else state.goal = cell;
    placeMarkers();
    requestRoute();
  }

  // ------------------------------------------------------------------ set-up

  function option(select, value, text) {
    const o = document.createElement("option");
    o.value = value;
    o.textContent = text;
    select.appendChild(o);
  }

  function overlayOpacity() { return Number($("opacity").value) / 100; }

  async function setUp() {
    const resp = await fetch("/api/info");
    info = await resp.json();
    if (!resp.ok) throw new Error(info.error || resp.statusText);
    H = info.image.height;
    W = info.image.width;
    $("image-name").textContent = info.image.name;
    document.title = "skyroute view: " + info.image.name;
    state.perception = info.default_perception;
    state.risk = info.risks[0];
    state.lam = info.default_lam;
    readHash();

    for (const r of info.risks) option($("risk"), r, r === "cvar" && info.alpha !== null
                                                       ? `cvar (α = ${info.alpha})` : r);
    $("risk").value = state.risk;
    for (const p of info.perceptions) option($("perception"), p.name, p.name);
    $("perception").value = state.perception;
    $("perception-row").hidden = info.perceptions.length < 2;
    const label = () => {
      const p = info.perceptions.find((x) => x.name === state.perception);
      $("perception-label").textContent = `perception "${p.name}": ${p.label}; ` +
        `${info.metres_per_pixel} m per pixel (${info.metres_per_pixel_source})`;
    };
    label();
    $("lam").max = String(LAST);
    $("lam").value = String(posOf(state.lam));
    $("snap").checked = state.snap;
    for (const c of info.classes) {
      const item = document.createElement("span");
      const swatch = document.createElement("i");
      swatch.style.background = `rgb(${c.colour.join(",")})`;
      item.append(swatch, c.name);
      item.title = `cost ${c.cost}` + (c.navigable ? ", navigable" : "");
      $("legend").appendChild(item);
    }
    for (const name of info.files) {
      const a = document.createElement("a");
      a.dataset.name = name;
      a.textContent = name;
      a.setAttribute("download", name);
      $("downloads").appendChild(a);
    }

    map = L.map("map", { crs: L.CRS.Simple, minZoom: -6, maxZoom: 6, zoomSnap: 0.25,
                         attributionControl: false, doubleClickZoom: false, boxZoom: false });
    const bounds = L.latLngBounds([[-H, 0], [0, W]]);
    const base = {}, over = {};
    for (const l of info.layers) {
      const layer = L.imageOverlay(layerUrl(l.name), bounds, {
        opacity: l.base ? 1 : overlayOpacity(), alt: l.title, className: "layer-" + l.name });
      layers[l.name] = layer;
      const title = document.createElement("span");
      title.title = l.title;
      title.textContent = l.name;
      (l.base ? base : over)[title.outerHTML] = layer;
    }
    layers[state.base].addTo(map);
    for (const name of state.overlays) layers[name].addTo(map);
    L.control.layers(base, over, { collapsed: false }).addTo(map);
    const nameOf = (layer) => Object.keys(layers).find((k) => layers[k] === layer);
    map.on("baselayerchange", (e) => { state.base = nameOf(e.layer); writeHash(); });
    map.on("overlayadd overlayremove", () => {
      state.overlays = info.layers.filter((l) => !l.base && map.hasLayer(layers[l.name]))
        .map((l) => l.name);
      writeHash();
    });
    map.fitBounds(bounds);
    map.on("click", onClick);
    map.on("mousemove", (e) => { onMove(e); if (stroke) paintAt(e.latlng); });
    map.on("mousedown", (e) => {
      if (!brushOn()) return;
      stroke = new Map();
      paintAt(e.latlng);
    });
    map.on("mouseup", endStroke);
    document.addEventListener("mouseup", endStroke);

    for (const c of info.classes) option($("brush-class"), c.name, `${c.name} (cost ${c.cost})`);
    $("brush-class").value = info.classes.some((c) => c.name === "building")
      ? "building" : info.classes[0].name;
    $("brush").addEventListener("change", () => {
      document.body.classList.toggle("painting", brushOn());
      if (brushOn()) map.dragging.disable(); else map.dragging.enable();
    });
    $("brush-size").addEventListener("input", () => {
      $("brush-size-value").textContent = $("brush-size").value + " px";
    });
    $("reset-observed").addEventListener("click", () => {
      afterObservation(post("/api/reset", {}));
    });
    showObserved({ generation: info.generation, observed_cells: info.observed_cells });

    $("lam").addEventListener("input", () => {
      state.lam = lamAt(Number($("lam").value));
      requestRoute();
    });
    $("risk").addEventListener("change", () => { state.risk = $("risk").value; requestRoute(); });
    $("perception").addEventListener("change", () => {
      state.perception = $("perception").value;
      label();
      requestRoute();
    });
    $("snap").addEventListener("change", () => { state.snap = $("snap").checked; requestRoute(); });
    $("opacity").addEventListener("input", () => {
      for (const l of info.layers) if (!l.base) layers[l.name].setOpacity(overlayOpacity());
    });
    $("clear").addEventListener("click", () => {
      state.start = state.goal = null;
      placeMarkers();
      requestRoute();
    });

    // for scripted checks (tests/test_web_browser.py): where a cell is on the screen
    window.skyrouteView = {
      map, state,
      containerPoint: (cell) => map.latLngToContainerPoint(latLngOf(cell)),
    };
    placeMarkers();
    requestRoute();
  }

  setUp().catch((err) => {
    $("error").textContent = "cannot start the viewer: " + err.message;
    setStatus("error");
  });
})();
