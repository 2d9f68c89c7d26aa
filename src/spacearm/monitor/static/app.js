// spacearm monitor page: WebSocket telemetry -> uPlot charts, parameter panel, status line.
// No inline code (CSP default-src 'self'); the session cookie was set by GET /?token=...
"use strict";
(function () {
  const HISTORY_S = 60;        // plotted history
  const FRAME_MS = 1000 / 30;  // redraw at most ~30 Hz
  const PLOT_H = 220;          // chart height (px)
  const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#ff7f0e", "#9467bd", "#8c564b",
                  "#e377c2", "#17becf", "#7f7f7f", "#bcbd22"];
  const $ = (id) => document.getElementById(id);

  // Drop the token from the address bar (it stays in the HttpOnly cookie).
  if (location.search.indexOf("token=") >= 0) {
    history.replaceState(null, "", location.pathname);
  }

  let columns = [];
  let idx = {};
  let plots = [];
  let rowsTotal = 0;
  let lastRow = null;
  let dirty = false;
  let lastDraw = 0;
  let params = {};
  const timing = { t: [], series: {} };
  let timingPlot = null;

  let plotDefs = [];    // the plots, from the server (spacearm.telemetry.display.plots_for)
  let schema = {};      // column -> {unit, frame, meaning, group}, from the server

  // The plots of `defs` (the server's plot list) over rows with columns `cols` (pure: also
  // used by replay.js, once per run). The page knows no column names: titles, labels, units
  // and display scales all come from the server, which derives them from the telemetry
  // schema; the Euler angles and condition numbers are display columns the server computes.
  function plotSpecs(defs, cols) {
    const idx = {};
    cols.forEach((c, i) => { idx[c] = i; });
    const specs = [];
    for (const p of defs || []) {
      const series = p.series.filter((s) => s.column in idx).map((s) => {
        const i = idx[s.column], k = s.scale;
        return { label: s.label, dash: s.dash, unit: s.unit, meaning: s.meaning,
                 column: s.column,
                 fn: (r) => { const v = r[i]; return v === null || v === undefined ? null : v * k; } };
      });
      if (series.length) {
        specs.push({ id: p.id, title: p.title, y: p.unit, log: p.log, series: series });
      }
    }
    return specs;
  }

  // A chart is as wide as its card (the grid of app.css decides how many cards fit a row):
  // the card's content width, measured after the card is in the page; `fit` keeps the chart
  // at that width whenever the card changes size (window resize, a scrollbar coming and going).
  function cardWidth(div) {
    const cs = getComputedStyle(div);
    const w = div.clientWidth - parseFloat(cs.paddingLeft) - parseFloat(cs.paddingRight);
    return Math.max(200, Math.floor(w));
  }

  function fit(div, u, height) {
    const ro = new ResizeObserver(() => {
      if (!div.isConnected) return;
      const w = cardWidth(div);
      if (w !== u.width) u.setSize({ width: w, height: height });
    });
    ro.observe(div);
    return ro;
  }

  function dropPlot(p) {
    p.ro.disconnect();
    p.u.destroy();
  }

  function makePlot(spec, container) {
    const div = document.createElement("div");
    div.className = "plot";
    div.id = "plot-" + spec.id;
    div.dataset.unit = spec.y;
    div.title = spec.series.map((s) => s.label + ": " + (s.meaning || "")).join("\n");
    container.appendChild(div);
    const series = [{ label: "t (s)" }];
    spec.series.forEach((s, i) => series.push({
      label: s.label, stroke: COLORS[i % COLORS.length], width: 1.25,
      dash: s.dash ? [6, 4] : undefined, spanGaps: false,
    }));
    const opts = {
      title: spec.title, width: cardWidth(div), height: PLOT_H,
      scales: { x: { time: false }, y: spec.log ? { distr: 3 } : {} },
      axes: [{ label: "t (s)" }, { label: spec.y }],
      series: series, legend: { live: true },
    };
    const data = [[]].concat(spec.series.map(() => []));
    const u = new uPlot(opts, data, div);
    return { spec: spec, data: data, u: u, div: div, ro: fit(div, u, PLOT_H) };
  }

  function resetPlots() {
    plots.forEach(dropPlot);
    if (timingPlot) dropPlot(timingPlot);
    $("plots").textContent = "";
    plots = plotSpecs(plotDefs, columns).map((s) => makePlot(s, $("plots")));
    timing.t = []; timing.series = {}; timingPlot = null;
    rowsTotal = 0; lastRow = null;
  }

  function addRows(rows) {
    const ti = idx.t;
    for (const r of rows) {
      const t = r[ti];
      for (const p of plots) {
        p.data[0].push(t);
        p.spec.series.forEach((s, i) => {
          const v = s.fn(r);
          p.data[i + 1].push(v === null || !isFinite(v) || (p.spec.log && v <= 0) ? null : v);
        });
      }
      lastRow = r;
    }
    if (window.spacearmView) window.spacearmView.addRows(columns, rows);   // the 3D view
    rowsTotal += rows.length;
    if (lastRow) {
      const tmin = lastRow[ti] - HISTORY_S;
      for (const p of plots) {
        const xs = p.data[0];
        let k = 0;
        while (k < xs.length && xs[k] < tmin) k++;
        if (k > 0) p.data.forEach((a) => a.splice(0, k));
      }
    }
    dirty = true;
  }

  function frame(ts) {
    if (dirty && ts - lastDraw >= FRAME_MS) {
      lastDraw = ts;
      dirty = false;
      for (const p of plots) p.u.setData(p.data);
      if (timingPlot) timingPlot.u.setData(timingPlot.data);
      const rc = $("rows-count");
      rc.textContent = String(rowsTotal);
      rc.dataset.count = String(rowsTotal);
      drawLatest();
    }
    requestAnimationFrame(frame);
  }

  let latestCells = {};
  let lastLatest = 0;
  function drawLatest() {
    const now = performance.now();
    if (!lastRow || now - lastLatest < 200) return;
    lastLatest = now;
    const body = $("latest").tBodies[0];
    if (body.rows.length !== columns.length) {
      body.textContent = "";
      latestCells = {};
      columns.forEach((c) => {
        const tr = body.insertRow();
        const info = schema[c] || {};
        const name = tr.insertCell();
        name.textContent = c;
        name.title = info.meaning ? info.meaning + (info.frame && info.frame !== "-"
          ? " (" + info.frame + ")" : "") : "";
        const td = tr.insertCell();
        td.dataset.col = c;
        latestCells[c] = td;
        const unit = tr.insertCell();
        unit.className = "unit";
        unit.dataset.unitOf = c;
        unit.textContent = info.unit || "";
      });
    }
    columns.forEach((c, i) => {
      const v = lastRow[i];
      latestCells[c].textContent = v === null ? "null" : String(Number(v.toPrecision(8)));
    });
  }

  // ---- status --------------------------------------------------------------------------------
  function onStatus(st) {
    const state = $("st-state");
    state.textContent = st.state || "?";
    state.dataset.state = st.state || "";
    $("st-t").textContent = typeof st.t === "number" ? st.t.toFixed(2) : "–";
    $("st-cycles").textContent = st.cycles === undefined ? "–" : String(st.cycles);
    let rec = st.recording || "off";
    if (st.recording && st.recording_closed) rec += " (complete)";
    $("st-rec").textContent = rec;
    $("st-reason").textContent = st.reason ? "reason: " + st.reason : "";
    const body = $("timing").tBodies[0];
    const tasks = Object.keys(st.timing || {});
    body.textContent = "";
    for (const name of tasks) {
      const tm = st.timing[name];
      const tr = body.insertRow();
      tr.dataset.task = name;
      [name, tm.p50_us, tm.p99_us, tm.max_us, tm.misses].forEach((v) => {
        tr.insertCell().textContent = v === undefined || v === null ? "–"
          : typeof v === "number" && !Number.isInteger(v) ? v.toFixed(1) : String(v);
      });
    }
    if (tasks.length && typeof st.t === "number" && st.state === "running") {
      if (!timingPlot || tasks.join() !== timingPlot.tasks) {
        if (timingPlot) { dropPlot(timingPlot); timingPlot.div.remove(); }
        timingPlot = makePlot({ id: "timing", title: "Task timing p99 (µs, from status)",
                                y: "µs", series: tasks.map((n) => ({ label: n })) }, $("plots"));
        timingPlot.tasks = tasks.join();
      }
      const d = timingPlot.data;
      d[0].push(st.t);
      tasks.forEach((n, i) => d[i + 1].push(st.timing[n].p99_us));
      const tmin = st.t - HISTORY_S;
      let k = 0;
      while (k < d[0].length && d[0][k] < tmin) k++;
      if (k) d.forEach((a) => a.splice(0, k));
      dirty = true;
    }
  }

  // ---- parameters ----------------------------------------------------------------------------
  function fmtValue(p) {
    return p.type === "bool" ? "" : String(p.value);
  }

  // a range bound, short: powers of ten as 1e12 / 1e-12 (the range column stays narrow)
  function fmtBound(x) {
    const a = Math.abs(x);
    if (a !== 0 && (a >= 1e5 || a < 1e-3)) return x.toExponential().replace("e+", "e");
    return String(x);
  }

  function buildParams(table) {
    params = table;
    const body = $("params").tBodies[0];
    body.textContent = "";
    for (const name of Object.keys(table)) {
      const p = table[name];
      const tr = body.insertRow();
      const label = tr.insertCell();
      const lab = document.createElement("label");
      lab.htmlFor = "param-" + name;
      lab.textContent = name;
      lab.title = p.description || "";
      label.appendChild(lab);
      const inp = document.createElement("input");
      inp.id = "param-" + name;
      inp.name = name;
      inp.dataset.type = p.type;
      if (p.type === "bool") {
        inp.type = "checkbox";
        inp.checked = !!p.value;
      } else {
        inp.type = "number";
        inp.step = p.type === "int" ? "1" : "any";
        inp.value = fmtValue(p);
      }
      inp.title = p.description || "";
      inp.addEventListener("input", () => inp.classList.add("dirty"));
      inp.addEventListener("change", () => inp.classList.add("dirty"));
      tr.insertCell().appendChild(inp);
      const range = tr.insertCell();
      range.className = "range";
      range.textContent = p.type === "bool" ? "bool"
        : (p.min_exclusive ? "(" : "[") + fmtBound(p.min) + ", " + fmtBound(p.max) + "]";
    }
  }

  function updateParams(table) {
    if (Object.keys(table).join() !== Object.keys(params).join()) { buildParams(table); return; }
    params = table;
    for (const name of Object.keys(table)) {
      const inp = $("param-" + name);
      if (!inp || inp.classList.contains("dirty") || document.activeElement === inp) continue;
      if (table[name].type === "bool") inp.checked = !!table[name].value;
      else inp.value = fmtValue(table[name]);
    }
  }

  function readInput(inp) {
    if (inp.dataset.type === "bool") return inp.checked;
    const raw = inp.value.trim();
    if (raw === "") return null;            // the server says why that is wrong
    const v = Number(raw);
    return isNaN(v) ? raw : v;
  }

  function showResult(state, text) {
    const el = $("params-result");
    el.dataset.state = state;
    el.textContent = text;
  }

  async function submitParams(ev) {
    ev.preventDefault();
    const changes = {};
    for (const name of Object.keys(params)) {
      const inp = $("param-" + name);
      if (inp && inp.classList.contains("dirty")) changes[name] = readInput(inp);
    }
    if (!Object.keys(changes).length) { showResult("idle", "nothing changed"); return; }
    showResult("pending", "sending…");
    try {
      const resp = await fetch("/api/params", {
        method: "POST", credentials: "same-origin",
        headers: { "Content-Type": "application/json" }, body: JSON.stringify(changes),
      });
      let body = {};
      try { body = await resp.json(); } catch (e) { body = { error: resp.statusText }; }
      if (resp.ok) {
        Object.keys(changes).forEach((n) => $("param-" + n).classList.remove("dirty"));
        const parts = Object.keys(body.changes || {}).map((n) => n + " = " + body.changes[n]);
        showResult("accepted", "accepted: " + parts.join(", ") + " (t = " +
                   (typeof body.t === "number" ? body.t.toFixed(2) : "?") + " s)");
        for (const n of Object.keys(body.changes || {})) {
          if (params[n]) params[n].value = body.changes[n];
        }
      } else {
        showResult("rejected", "rejected (" + resp.status + "): " + (body.error || "error"));
      }
    } catch (e) {
      showResult("rejected", "rejected: " + e);
    }
  }

  function resetParams() {
    for (const name of Object.keys(params)) {
      const inp = $("param-" + name);
      if (inp) inp.classList.remove("dirty");
    }
    updateParams(params);
    showResult("idle", "");
  }

  // ---- WebSocket -----------------------------------------------------------------------------
  let backoff = 500;
  function connect() {
    const proto = location.protocol === "https:" ? "wss://" : "ws://";
    const ws = new WebSocket(proto + location.host + "/ws");
    const conn = $("st-conn");
    ws.onopen = () => { conn.textContent = "live"; conn.classList.remove("down"); backoff = 500; };
    ws.onclose = () => {
      conn.textContent = "disconnected (retrying)";
      conn.classList.add("down");
      setTimeout(connect, backoff);
      backoff = Math.min(10000, backoff * 2);
    };
    ws.onmessage = (ev) => {
      let msg;
      try { msg = JSON.parse(ev.data); } catch (e) { return; }
      if (msg.type === "hello") {
        plotDefs = msg.plots || [];
        schema = {};
        (msg.schema || []).forEach((e) => { schema[e.name] = e; });
      }
      if (msg.type === "hello" || (msg.type === "telemetry" && msg.columns)) {
        const cols = msg.columns;
        if (cols.join() !== columns.join() || msg.type === "hello") {
          columns = cols;
          idx = {};
          columns.forEach((c, i) => { idx[c] = i; });
          resetPlots();
          if (window.spacearmView) window.spacearmView.resetPath();
        }
      }
      if (msg.type === "telemetry") addRows(msg.rows);
      else if (msg.type === "status") onStatus(msg);
      else if (msg.type === "params") updateParams(msg.params);
    };
  }

  async function init() {
    // the 3D view's robot, and the mode: "replay" hands the page to replay.js (no WebSocket)
    let scene = null;
    try {
      const r = await fetch("/api/scene", { credentials: "same-origin" });
      if (r.ok) scene = await r.json();
    } catch (e) { scene = null; }
    if (scene && window.spacearmView) window.spacearmView.setScene(scene);
    if (scene && scene.mode === "replay" && window.spacearmReplay) {
      window.spacearmReplay.start(scene);
      return;
    }
    if (!scene || !scene.robots.length) document.body.classList.add("no-view");
    $("params-form").addEventListener("submit", submitParams);
    $("params-reset").addEventListener("click", resetParams);
    try {
      const resp = await fetch("/api/params", { credentials: "same-origin" });
      if (resp.ok) buildParams(await resp.json());
      else showResult("rejected", "could not load parameters (" + resp.status + ")");
    } catch (e) {
      showResult("rejected", "could not load parameters: " + e);
    }
    connect();
    requestAnimationFrame(frame);
  }

  window.spacearmMonitor = { plotSpecs: plotSpecs, COLORS: COLORS, onStatus: onStatus,
                             cardWidth: cardWidth, fit: fit };

  if (document.readyState === "loading") document.addEventListener("DOMContentLoaded", init);
  else init();
})();
