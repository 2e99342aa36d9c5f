// The replay page (gcs_tools/replay.py writes it into replay.html; gcs_tools/live.py serves
// it): Plotly figures drawn from the data of gcs_tools/replay_data.py, a slider over the
// simulated time with play/pause and speed, and a cursor at the slider's time on every plot.
// Map convention: east to the right, north up, equal scales. window.replay is the page's
// interface for the browser tests (tests/e2e/test_browser.py).
"use strict";
(function () {
  const COLORS = ["#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b",
    "#e377c2", "#17becf", "#bcbd22", "#7f7f7f"];
  const CAUSES = { snr: "#ff7f0e", collision: "#d62728", half_duplex: "#9467bd",
    blackout: "#7f7f7f", out_of_range: "#8c564b" };
  const FPS = 15;  // redraws per wall second while playing
  const byId = (id) => document.getElementById(id);
  const color = (k) => COLORS[k % COLORS.length];
  let D = null;  // the data
  let T = 0;  // the slider's time, simulated s
  let tMin = 0, tMax = 0;
  let playing = false, follow = true, lastTick = null, idx = {};

  // Last index i with t[i] <= x (-1 if none).
  function bisect(t, x) {
    if (!t.length || x < t[0]) return -1;
    let lo = 0, hi = t.length - 1;
    while (lo < hi) {
      const mid = (lo + hi + 1) >> 1;
      if (t[mid] <= x) lo = mid; else hi = mid - 1;
    }
    return lo;
  }
  function interp(t, y, x, i) {
    if (i < 0 || y[i] == null) return null;
    if (i >= t.length - 1 || y[i + 1] == null || t[i + 1] <= t[i]) return y[i];
    return y[i] + (x - t[i]) / (t[i + 1] - t[i]) * (y[i + 1] - y[i]);
  }
  // A vehicle at time x (null before its first and a second past its last sample).
  function stateAt(v, x) {
    const i = bisect(v.t, x);
    if (i < 0 || x > v.t[v.t.length - 1] + 1.0) return null;
    const s = {};
    for (const k of ["n", "e", "d", "e_y", "e_z", "xi"]) s[k] = interp(v.t, v[k], x, i);
    if (v.true) for (const k of ["n", "e", "d"]) s["true_" + k] = interp(v.t, v.true[k], x, i);
    return s;
  }
  const norm = (a, b) => (a == null || b == null ? null : Math.hypot(a, b));
  const fmt = (x, d) => (x == null ? "-" : x.toFixed(d));

  function cursor(x) {
    return { type: "line", xref: "x", yref: "paper", x0: x, x1: x, y0: 0, y1: 1,
      line: { color: "#444", width: 1, dash: "dot" } };
  }
  function timeLayout(title, ytitle, extra) {
    return Object.assign({ title: { text: title, font: { size: 14 } },
      margin: { l: 55, r: 10, t: 30, b: 35 }, xaxis: { title: { text: "t (s)" } },
      yaxis: { title: { text: ytitle } }, shapes: [cursor(T)], legend: { font: { size: 10 } },
      hovermode: "x" }, extra || {});
  }

  function mapFigure() {
    const traces = [], V = D.vehicles, truth = V.some((v) => v.true);
    idx = {};
    traces.push({ x: D.path.e, y: D.path.n, mode: "lines", name: "reference path",
      line: { color: "#000", dash: "dash", width: 1 }, hoverinfo: "skip" });
    V.forEach((v, k) => {
      const line = D.lines[String(v.id)];
      if (line) traces.push({ x: line.e, y: line.n, mode: "lines", showlegend: false,
        line: { color: color(k), width: 0.6, dash: "dot" }, opacity: 0.5, hoverinfo: "skip" });
    });
    V.forEach((v, k) => {
      traces.push({ x: v.e, y: v.n, mode: "lines", name: `${v.id}` + (truth ? " believed" : ""),
        line: { color: color(k), width: 1.5, dash: truth ? "dash" : "solid" },
        text: v.t.map((t) => `t ${t} s`), hoverinfo: "text+name" });
      if (v.true) traces.push({ x: v.true.e, y: v.true.n, mode: "lines", name: `${v.id} true`,
        line: { color: color(k), width: 1.5 }, hoverinfo: "name" });
    });
    idx.edges = [];
    D.edges.forEach(([a, b]) => {
      idx.edges.push(traces.length);
      traces.push({ x: [], y: [], mode: "lines", showlegend: false, hoverinfo: "text",
        line: { color: "#2ca02c", width: 3 }, opacity: 0.7, name: `link ${a}-${b}` });
    });
    idx.shape = traces.length;
    traces.push({ x: [], y: [], mode: "lines", name: "formation shape", fill: "toself",
      fillcolor: "rgba(100,100,100,0.08)", line: { color: "#666", width: 1 },
      hoverinfo: "skip" });
    if (truth) {
      idx.truePos = traces.length;
      traces.push({ x: [], y: [], mode: "markers", name: "true position", hoverinfo: "text",
        marker: { size: 11, symbol: "circle-open", line: { width: 2 },
          color: V.map((v, k) => color(k)) } });
    }
    idx.pos = traces.length;
    traces.push({ x: [], y: [], mode: "markers+text", name: "vehicles", hoverinfo: "text",
      text: V.map((v) => String(v.id)), textposition: "top center",
      marker: { size: 10, color: V.map((v, k) => color(k)), line: { color: "#000", width: 1 } } });
    const box = bounds(V.flatMap((v) => [[v.e, v.n]].concat(v.true ? [[v.true.e, v.true.n]] : [])));
    const layout = { title: { text: "top view (east right, north up)", font: { size: 14 } },
      margin: { l: 55, r: 10, t: 30, b: 40 }, hovermode: "closest",
      xaxis: { title: { text: "east (m)" }, range: box ? box[0] : undefined },
      yaxis: { title: { text: "north (m)" }, scaleanchor: "x", scaleratio: 1,
        range: box ? box[1] : undefined },
      legend: { font: { size: 10 } }, uirevision: "map" };
    return [traces, layout];
  }

  // [[e0, e1], [n0, n1]] around every point of the tracks (null without any), with a margin:
  // the path may run far beyond where the vehicles got.
  function bounds(pairs) {
    let e0 = Infinity, e1 = -Infinity, n0 = Infinity, n1 = -Infinity;
    for (const [es, ns] of pairs) {
      es.forEach((e, i) => {
        const n = ns[i];
        if (e == null || n == null) return;
        e0 = Math.min(e0, e); e1 = Math.max(e1, e); n0 = Math.min(n0, n); n1 = Math.max(n1, n);
      });
    }
    if (!isFinite(e0)) return null;
    const m = 0.08 * Math.max(e1 - e0, n1 - n0, 20);
    return [[e0 - m, e1 + m], [n0 - m, n1 + m]];
  }

  // The formation at the slider's time: each vehicle relative to the vehicles' centroid (same
  // axes as the top view), the shape and the links between them.
  function shapeFigure() {
    const traces = [], V = D.vehicles;
    const reach = Math.max(5, ...D.offsets.map((o) => Math.hypot(o[0], o[1]))) * 1.6;
    idx.shapeEdges = [];
    D.edges.forEach(([a, b]) => {
      idx.shapeEdges.push(traces.length);
      traces.push({ x: [], y: [], mode: "lines", showlegend: false, hoverinfo: "text",
        line: { color: "#2ca02c", width: 3 }, opacity: 0.7 });
    });
    idx.shapeRing = traces.length;
    traces.push({ x: [], y: [], mode: "lines", showlegend: false, fill: "toself",
      fillcolor: "rgba(100,100,100,0.08)", line: { color: "#666", width: 1 }, hoverinfo: "skip" });
    idx.shapePos = traces.length;
    traces.push({ x: [], y: [], mode: "markers+text", showlegend: false, hoverinfo: "text",
      text: V.map((v) => String(v.id)), textposition: "top center",
      marker: { size: 12, color: V.map((v, k) => color(k)), line: { color: "#000", width: 1 } } });
    return [traces, { title: { text: "formation at t (about its centroid; east right, north up)",
      font: { size: 14 } }, margin: { l: 45, r: 10, t: 30, b: 35 }, showlegend: false,
      xaxis: { title: { text: "east (m)" }, range: [-reach, reach] },
      yaxis: { title: { text: "north (m)" }, range: [-reach, reach], scaleanchor: "x",
        scaleratio: 1 }, hovermode: "closest", uirevision: "shape" }];
  }

  function depthFigure() {
    const traces = [];
    D.vehicles.forEach((v, k) => {
      traces.push({ x: v.t, y: v.d, mode: "lines", name: `${v.id}`, line: { color: color(k) } });
      if (v.true) traces.push({ x: v.t, y: v.true.d, mode: "lines", name: `${v.id} true`,
        line: { color: color(k), dash: "dot" } });
    });
    return [traces, timeLayout("depth", "down (m)",
      { yaxis: { title: { text: "down (m)" }, autorange: "reversed" }, uirevision: "depth" })];
  }

  function errorFigure() {
    const traces = [];
    D.vehicles.forEach((v, k) => {
      traces.push({ x: v.t, y: v.e_y.map((ey, i) => norm(ey, v.e_z[i])), mode: "lines",
        name: `|e| ${v.id}`, line: { color: color(k) } });
      if (v.nav_err) traces.push({ x: v.t, y: v.nav_err, mode: "lines",
        name: `nav error ${v.id}`, line: { color: color(k), dash: "dot" } });
    });
    traces.push({ x: D.formation.t, y: D.formation.spread, mode: "lines",
      name: "formation error", line: { color: "#000", dash: "dash" } });
    return [traces, timeLayout("cross-track |(e_y, e_z)| and formation error (m)", "m",
      { yaxis: { title: { text: "m" }, type: "log" }, uirevision: "err" })];
  }

  // Per second over all vehicles: samples delivered and lost (by cause) of the neighbours'.
  function linkTotals() {
    const sum = {};
    for (const L of Object.values(D.links)) {
      L.t.forEach((t, i) => {
        const s = sum[t] || (sum[t] = { delivered: 0, lost: 0 });
        for (const key of Object.keys(L)) if (key !== "t") s[key] = (s[key] || 0) + L[key][i];
      });
    }
    const ts = Object.keys(sum).map(Number).sort((a, b) => a - b);
    return [ts, sum];
  }
  function linkFigure() {
    const [ts, sum] = linkTotals(), traces = [];
    traces.push({ x: ts, y: ts.map((t) => sum[t].delivered), mode: "lines", name: "delivered",
      line: { color: "#2ca02c", shape: "hv" } });
    for (const [cause, c] of Object.entries(CAUSES)) {
      if (!ts.some((t) => sum[t][cause])) continue;
      traces.push({ x: ts, y: ts.map((t) => sum[t][cause] || 0), type: "bar",
        name: `lost: ${cause}`, marker: { color: c }, yaxis: "y2" });
    }
    const causes = ts.map((t) => Object.keys(CAUSES).reduce((a, c) => a + (sum[t][c] || 0), 0));
    if (ts.some((t, i) => sum[t].lost > causes[i])) traces.push({ x: ts,
      y: ts.map((t, i) => Math.max(0, sum[t].lost - causes[i])), type: "bar",
      name: "lost (other)", marker: { color: "#000" }, yaxis: "y2" });
    return [traces, timeLayout("links: neighbours' samples per second (all vehicles)",
      "delivered / s", { barmode: "stack", bargap: 0, uirevision: "links",
        yaxis: { title: { text: "delivered / s" }, rangemode: "tozero" },
        yaxis2: { title: { text: "lost / s" }, overlaying: "y", side: "right",
          rangemode: "tozero", showgrid: false } })];
  }

  // An edge's colour from the worse end's delivery in the second at time x.
  function edgeState(a, b, x) {
    let worst = null;
    const parts = [];
    for (const j of [a, b]) {
      const L = D.links[String(j)];
      if (!L) continue;
      const i = bisect(L.t, x);
      if (i < 0) continue;
      const rx = L.delivered[i], lost = L.lost ? L.lost[i] : 0;
      const r = rx + lost > 0 ? rx / (rx + lost) : null;
      const why = Object.keys(CAUSES).filter((c) => L[c] && L[c][i]).map((c) => `${c} ${L[c][i]}`);
      parts.push(`${j}: ${rx} delivered, ${lost} lost` + (why.length ? ` (${why.join(", ")})` : ""));
      if (r != null && (worst == null || r < worst)) worst = r;
    }
    const c = worst == null ? "#999" : worst >= 0.9 ? "#2ca02c" : worst >= 0.5 ? "#ff7f0e" : "#d62728";
    return [c, `link ${a}-${b} at ${Math.floor(x)} s: ` + parts.join("; ")];
  }

  function render() {
    const x = T, states = D.vehicles.map((v) => stateAt(v, x));
    byId("time").textContent = `t = ${x.toFixed(1)} s of ${tMax.toFixed(1)} s`;
    byId("slider").value = x;
    const map = byId("map"), ids = [idx.pos, idx.shape], upd = { x: [], y: [], hovertext: [] };
    upd.x.push(states.map((s) => (s ? s.e : null)));
    upd.y.push(states.map((s) => (s ? s.n : null)));
    upd.hovertext.push(states.map((s, k) => s ? `vehicle ${D.vehicles[k].id}: n ${fmt(s.n, 1)}` +
      ` e ${fmt(s.e, 1)} d ${fmt(s.d, 1)} m, |e| ${fmt(norm(s.e_y, s.e_z), 2)} m` : ""));
    const ring = states.filter((s) => s);
    upd.x.push(ring.length > 2 ? [...ring.map((s) => s.e), ring[0].e] : ring.map((s) => s.e));
    upd.y.push(ring.length > 2 ? [...ring.map((s) => s.n), ring[0].n] : ring.map((s) => s.n));
    upd.hovertext.push("");
    if (idx.truePos !== undefined) {
      ids.push(idx.truePos);
      upd.x.push(states.map((s) => (s ? s.true_e : null)));
      upd.y.push(states.map((s) => (s ? s.true_n : null)));
      upd.hovertext.push(states.map((s, k) => s ? `vehicle ${D.vehicles[k].id} true: n ` +
        `${fmt(s.true_n, 1)} e ${fmt(s.true_e, 1)} m` : ""));
    }
    const colors = [];
    D.edges.forEach(([a, b], m) => {
      const ka = D.vehicles.findIndex((v) => v.id === a), kb = D.vehicles.findIndex((v) => v.id === b);
      const sa = ka >= 0 ? states[ka] : null, sb = kb >= 0 ? states[kb] : null;
      const [c, text] = edgeState(a, b, x);
      ids.push(idx.edges[m]);
      upd.x.push(sa && sb ? [sa.e, sb.e] : []);
      upd.y.push(sa && sb ? [sa.n, sb.n] : []);
      upd.hovertext.push([text, text]);
      colors.push(c);
    });
    Plotly.restyle(map, upd, ids);
    if (colors.length) Plotly.restyle(map, { "line.color": colors }, idx.edges);
    const live = states.filter((s) => s), ce = live.reduce((a, s) => a + s.e, 0) / (live.length || 1);
    const cn = live.reduce((a, s) => a + s.n, 0) / (live.length || 1);
    const rel = (s, k) => (s ? s[k] - (k === "e" ? ce : cn) : null);
    const sx = [states.map((s) => rel(s, "e"))], sy = [states.map((s) => rel(s, "n"))];
    const sh = [states.map((s, k) => s ? `vehicle ${D.vehicles[k].id}: ${fmt(rel(s, "e"), 2)} m ` +
      `east, ${fmt(rel(s, "n"), 2)} m north of the centroid` : "")];
    sx.push(upd.x[1].map((e) => e - ce)); sy.push(upd.y[1].map((n) => n - cn)); sh.push("");
    D.edges.forEach((_, m) => {
      const j = ids.indexOf(idx.edges[m]);
      sx.push(upd.x[j].map((e) => e - ce)); sy.push(upd.y[j].map((n) => n - cn));
      sh.push(upd.hovertext[j]);
    });
    const shape = byId("shape");
    Plotly.restyle(shape, { x: sx, y: sy, hovertext: sh },
      [idx.shapePos, idx.shapeRing, ...idx.shapeEdges]);
    if (colors.length) Plotly.restyle(shape, { "line.color": colors }, idx.shapeEdges);
    for (const id of ["depth", "errors", "links"]) {
      Plotly.relayout(byId(id), { "shapes[0].x0": x, "shapes[0].x1": x });
    }
    const rows = byId("readout").tBodies[0];
    D.vehicles.forEach((v, k) => {
      const s = states[k], r = rows.rows[k];
      r.dataset.north = s ? s.n : "";
      r.dataset.east = s ? s.e : "";
      r.cells[1].textContent = s ? fmt(s.n, 2) : "-";
      r.cells[2].textContent = s ? fmt(s.e, 2) : "-";
      r.cells[3].textContent = s ? fmt(s.d, 2) : "-";
      r.cells[4].textContent = s ? fmt(norm(s.e_y, s.e_z), 3) : "-";
      r.cells[5].textContent = s ? fmt(s.xi, 2) : "-";
      r.cells[6].textContent = s && s.true_n != null ? fmt(Math.hypot(s.n - s.true_n,
        s.e - s.true_e), 2) : "-";
    });
    const shown = D.texts.filter((m) => m[0] <= x + 1e-6).slice(-6);
    byId("texts").textContent = shown.map((m) => `${m[0].toFixed(1)} s  vehicle ${m[1]}: ${m[3]}`)
      .join("\n");
  }

  function setTime(x) {
    T = Math.min(Math.max(x, tMin), tMax);
    follow = T >= tMax - 1e-6;
    render();
    return T;
  }

  function tick(now) {
    if (!playing) return;
    if (lastTick !== null && now - lastTick >= 1000 / FPS) {
      const speed = Number(byId("speed").value);
      const next = T + (now - lastTick) / 1000 * speed;
      lastTick = now;
      setTime(next);
      if (next >= tMax && !D.live) { playing = false; byId("play").textContent = "play"; }
    } else if (lastTick === null) lastTick = now;
    requestAnimationFrame(tick);
  }

  function range() {
    const ts = D.vehicles.filter((v) => v.t.length);
    tMin = ts.length ? Math.min(...ts.map((v) => v.t[0])) : 0;
    tMax = ts.length ? Math.max(...ts.map((v) => v.t[v.t.length - 1])) : 0;
    const sl = byId("slider");
    sl.min = tMin; sl.max = tMax; sl.step = 0.1;
  }

  function table() {
    const body = byId("readout").tBodies[0];
    body.innerHTML = "";
    D.vehicles.forEach((v, k) => {
      const r = body.insertRow();
      r.dataset.vehicle = v.id;
      for (let c = 0; c < 7; c++) r.insertCell();
      r.cells[0].innerHTML = `<span style="color:${color(k)}">&#9679;</span> ${v.id}`;
    });
  }

  function draw() {
    range();
    table();
    const cfg = { responsive: true, displaylogo: false };
    byId("title").textContent = `${D.scenario}: ${D.vehicles.length} vehicles, ` +
      `${D.duration} s, u_d ${D.u_d} m/s` + (D.live ? " (live)" : "");
    const figs = { map: mapFigure(), shape: shapeFigure(), depth: depthFigure(),
      errors: errorFigure(), links: linkFigure() };
    for (const [id, [traces, layout]] of Object.entries(figs)) {
      if (id !== "map" && id !== "shape") layout.shapes = [cursor(T)];
      Plotly.react(byId(id), traces, layout, cfg);
    }
    if (D.live && follow) T = tMax;
    setTime(T);
  }

  async function poll() {
    try {
      const r = await fetch(D.live, { cache: "no-store" });
      if (!r.ok) throw new Error(`HTTP ${r.status}`);
      const fresh = await r.json();
      fresh.live = D.live;
      const keep = follow;
      D = fresh;
      follow = keep;
      draw();
      byId("status").textContent = `live: updated ${new Date().toLocaleTimeString()}` +
        (fresh.done ? "; the run has ended" : "");
      if (fresh.done) return;
    } catch (e) {
      byId("status").textContent = `live: no answer from the run (${e.message}); it has ended?`;
      return;
    }
    setTimeout(poll, 1000);
  }

  function start(data) {
    D = data;
    byId("play").onclick = () => {
      playing = !playing;
      byId("play").textContent = playing ? "pause" : "play";
      if (playing) { if (T >= tMax && !D.live) setTime(tMin); lastTick = null; requestAnimationFrame(tick); }
    };
    byId("slider").oninput = (ev) => setTime(Number(ev.target.value));
    draw();
    window.replay = { setTime, time: () => T, range: () => [tMin, tMax],
      positions: () => Object.fromEntries(D.vehicles.map((v) => {
        const s = stateAt(v, T);
        return [v.id, s ? [s.n, s.e, s.d] : null];
      })),
      data: () => D, ready: true };
    if (D.live) setTimeout(poll, 1000);
  }

  window.startReplay = start;
})();
