// pendulum-web's page: the live bus (a WebSocket of JSON frames from pendulum-web) or a recorded
// run (one JSON document of the same form), drawn the same way: the cart and the rod to scale,
// strip charts against the reference, the mode as a band with its events, the status panels and
// the operator console. Everything the page names (modes, commands, drive states, the track) comes
// from the server, which reads it from the generated LCM types and the daemon's settings.
"use strict";
(() => {
  const $ = (id) => document.getElementById(id);
  const MODE_COLORS = {
    WAITING: "#9aa3b0", HOMING: "#8957e5", SWINGUP: "#e3882f", BALANCE: "#2da44e",
    SAFE: "#d4a72c", FAULT: "#cf222e", STOPPED: "#57606a",
  };
  const DEG = 180 / Math.PI;
  const KEEP_LATENCIES = 20000;

  const state = {
    meta: null, login: false, canLogin: false, view: "live", run: null, follow: true,
    tEnd: null, window: 10, ws: null, retry: 0, retryAt: 0, connected: false,
    lastFrameAt: 0, lastSeq: null, frames: 0, dropped: 0, playing: false, playFrom: null,
    dirty: true, lastChartDraw: 0, pendingLatency: [], files: [],
  };
  // Read by the tests and the benchmark: what the page received and how late.
  // drawn: [utime, angle] of each card sample the picture showed (the last 2000).
  const stats = window.pendulumStats = {frames: 0, dropped: 0, latency_ms: [], reconnects: 0,
    drawn: []};

  // ---- the data ----------------------------------------------------------------------------
  class Store {
    constructor() { this.reset(null, null); }

    reset(base, keep) {
      this.base = base;
      this.keep = keep;            // seconds kept live; null: a recorded run, everything
      this.series = {};
      this.events = [];
      this.eventKeys = new Set();
      this.status = null;
      this.drive = null;
      this.latest = null;
      this.counts = null;
    }

    load(snap, keep) {
      this.reset(snap.base, keep);
      for (const [k, s] of Object.entries(snap.series || {})) {
        this.series[k] = {cols: s.cols, data: s.data.map((c) => c.slice())};
      }
      this.addEvents(snap.events || []);
      this.status = snap.status || null;
      this.drive = snap.drive_status || null;
      this.latest = snap.latest || null;
      this.counts = snap.counts || null;
    }

    // Rows newer than the last one kept (a page that just connected may see a row twice).
    append(frame) {
      if (this.base === null) this.base = frame.base;
      const added = {};
      for (const [k, cols] of Object.entries(frame.series || {})) {
        const s = this.series[k];
        if (!s) continue;
        const t = cols[0];
        const have = s.data[0];
        const last = have.length ? have[have.length - 1] : -Infinity;
        let i = 0;
        while (i < t.length && t[i] <= last) i++;
        for (let c = 0; c < cols.length; c++) {
          for (let j = i; j < t.length; j++) s.data[c].push(cols[c][j]);
        }
        added[k] = t.slice(i);
      }
      this.addEvents(frame.events || []);
      if (frame.status) this.status = frame.status;
      if (frame.drive_status) this.drive = frame.drive_status;
      if (frame.latest) this.latest = frame.latest;
      if (frame.counts) this.counts = frame.counts;
      this.trim();
      return added;
    }

    addEvents(list) {
      for (const e of list) {
        const key = e.kind + ":" + e.utime + ":" + (e.seq ?? e.command);
        if (this.eventKeys.has(key)) continue;
        this.eventKeys.add(key);
        this.events.push(e);
      }
    }

    trim() {
      if (this.keep === null) return;
      const tNew = this.newest();
      if (tNew === null) return;
      const tMin = tNew - this.keep;
      for (const s of Object.values(this.series)) {
        const t = s.data[0];
        let n = 0;
        while (n < t.length && t[n] < tMin) n++;
        // In batches: shifting arrays at every frame would cost more than keeping a little.
        if (n > 256 || (n > 0 && n > t.length / 10)) for (const c of s.data) c.splice(0, n);
      }
      if (this.events.length > 2000) this.events.splice(0, this.events.length - 2000);
    }

    range() {
      let lo = Infinity, hi = -Infinity;
      for (const s of Object.values(this.series)) {
        const t = s.data[0];
        if (t.length) { lo = Math.min(lo, t[0]); hi = Math.max(hi, t[t.length - 1]); }
      }
      return lo <= hi ? [lo, hi] : null;
    }

    newest() {
      const r = this.range();
      return r ? r[1] : null;
    }

    col(k, name) {
      const s = this.series[k];
      if (!s) return [];
      return s.data[s.cols.indexOf(name)];
    }

    // Index of the last row at or before t (-1: none).
    indexAt(k, t) {
      const ts = this.col(k, "t");
      let lo = 0, hi = ts.length - 1, ans = -1;
      while (lo <= hi) {
        const mid = (lo + hi) >> 1;
        if (ts[mid] <= t) { ans = mid; lo = mid + 1; } else hi = mid - 1;
      }
      return ans;
    }

    row(k, i) {
      const s = this.series[k];
      const out = {};
      s.cols.forEach((c, j) => { out[c] = s.data[j][i]; });
      return out;
    }

    // The mode at time t, from the events and the status messages.
    modeAt(t) {
      let mode = null, tm = -Infinity;
      const i = this.indexAt("ctrl", t);
      if (i >= 0) { mode = this.col("ctrl", "mode")[i]; tm = this.col("ctrl", "t")[i]; }
      for (const e of this.events) {
        if (e.kind === "mode" && e.t <= t && e.t >= tm) { mode = e.to; tm = e.t; }
      }
      return mode;
    }
  }
  const store = new Store();

  // ---- formatting ------------------------------------------------------------------------
  const pad2 = (n) => String(n).padStart(2, "0");
  function clock(v, ms) {
    if (v === null || v === undefined || store.base === null) return "-";
    const d = new Date((store.base + v) * 1000);
    let s = pad2(d.getHours()) + ":" + pad2(d.getMinutes()) + ":" + pad2(d.getSeconds());
    if (ms) s += "." + String(d.getMilliseconds()).padStart(3, "0");
    return s;
  }
  const fix = (v, d) => (v === null || v === undefined || Number.isNaN(v)) ? "-" : Number(v).toFixed(d);
  const modeName = (m) => (state.meta && state.meta.modes[m]) || (m === null || m === undefined ? "-" : String(m));
  const hex = (v, w) => (v === null || v === undefined) ? "-" : "0x" + ((v & 0xffff) >>> 0).toString(16).padStart(w, "0");

  function setKV(table, rows) {
    const html = [];
    for (const [k, v, cls] of rows) {
      html.push("<tr><td>" + esc(k) + "</td><td" + (cls ? ' class="' + cls + '"' : "") + ">" +
        esc(String(v)) + "</td></tr>");
    }
    table.innerHTML = html.join("");
  }
  function esc(s) {
    return s.replace(/[&<>"']/g, (c) => ({"&": "&amp;", "<": "&lt;", ">": "&gt;", '"': "&quot;", "'": "&#39;"}[c]));
  }

  // ---- the picture -----------------------------------------------------------------------
  const rig = $("rig");
  function drawRig(sample, ref, force) {
    const g = state.meta && state.meta.geometry;
    // The canvas at the size it is shown, in device pixels: sharp text, the same drawing.
    const dpr = window.devicePixelRatio || 1;
    const cw0 = Math.round(rig.clientWidth * dpr), ch0 = Math.round(rig.clientWidth * 1.36 * dpr);
    if (cw0 > 0 && (rig.width !== cw0 || rig.height !== ch0)) { rig.width = cw0; rig.height = ch0; }
    const ctx = rig.getContext("2d");
    const W = rig.width, H = rig.height;
    const px1 = dpr;
    ctx.clearRect(0, 0, W, H);
    if (!g) return;
    const rod = 2 * g.rod_cg;                     // a uniform rod: twice pivot-to-centre
    const stop = g.end_stop;
    const s = Math.min((W - 30) / (2 * stop + 0.06), (H - 60) / (2 * rod + 0.1));
    const cx = W / 2, cy = H / 2;
    const X = (x) => cx + x * s;
    // The track, its end stops and the supervisor's track limit.
    ctx.fillStyle = "#c9ced6";
    ctx.fillRect(X(-stop), cy + 0.03 * s, 2 * stop * s, 4);
    ctx.fillStyle = "#57606a";
    ctx.fillRect(X(-stop) - 10, cy - 0.04 * s, 10, 0.1 * s);
    ctx.fillRect(X(stop), cy - 0.04 * s, 10, 0.1 * s);
    ctx.strokeStyle = "#cf222e";
    ctx.setLineDash([5, 4]);
    ctx.lineWidth = 1;
    for (const x of [-g.track_limit, g.track_limit]) {
      ctx.beginPath(); ctx.moveTo(X(x), cy - rod * s - 4); ctx.lineTo(X(x), cy + 0.06 * s); ctx.stroke();
    }
    ctx.setLineDash([]);
    ctx.fillStyle = "#6b7383";
    ctx.font = (11 * px1) + "px sans-serif";
    ctx.fillText("end stops ±" + fix(stop, 2) + " m", X(-stop) - 8, cy + 0.03 * s + 18);
    ctx.fillText("track limit ±" + fix(g.track_limit, 2) + " m", X(-g.track_limit) + 4, cy - rod * s - 8);
    ctx.fillRect(cx - 0.5, cy + 0.03 * s, 1, 8);
    // The reference pose, faint.
    if (ref && Number.isFinite(ref.xr1)) {
      const px = X(ref.xr1), tipx = px + rod * s * Math.sin(ref.xr2), tipy = cy - rod * s * Math.cos(ref.xr2);
      ctx.strokeStyle = "rgba(31,111,235,.35)";
      ctx.lineWidth = 5;
      ctx.beginPath(); ctx.moveTo(px, cy); ctx.lineTo(tipx, tipy); ctx.stroke();
    }
    if (!sample) return;
    const px = X(sample.q1);
    const cw = 0.14 * s, ch = 0.06 * s;
    // The force on the cart (the daemon's command), as an arrow.
    if (force !== null && force !== undefined && g.force_max > 0) {
      const len = (force / g.force_max) * 0.25 * s;
      ctx.strokeStyle = "#e3882f"; ctx.fillStyle = "#e3882f"; ctx.lineWidth = 3;
      ctx.beginPath(); ctx.moveTo(px, cy + ch); ctx.lineTo(px + len, cy + ch); ctx.stroke();
      if (Math.abs(len) > 4) {
        const d = Math.sign(len);
        ctx.beginPath(); ctx.moveTo(px + len + d * 7, cy + ch); ctx.lineTo(px + len, cy + ch - 5);
        ctx.lineTo(px + len, cy + ch + 5); ctx.fill();
      }
    }
    ctx.fillStyle = "#1d2330";
    ctx.fillRect(px - cw / 2, cy - ch / 2, cw, ch);
    const tipx = px + rod * s * Math.sin(sample.q2), tipy = cy - rod * s * Math.cos(sample.q2);
    ctx.strokeStyle = "#1f6feb"; ctx.lineWidth = 6; ctx.lineCap = "round";
    ctx.beginPath(); ctx.moveTo(px, cy); ctx.lineTo(tipx, tipy); ctx.stroke();
    ctx.fillStyle = "#fff";
    ctx.beginPath(); ctx.arc(px, cy, 4, 0, 2 * Math.PI); ctx.fill();
    ctx.fillStyle = "#1d2330";
    ctx.font = (13 * px1) + "px sans-serif";
    ctx.fillText("rod " + fix(sample.q2 * DEG, 2) + "°   cart " + fix(sample.q1 * 1000, 1) + " mm" +
      (force !== null && force !== undefined ? "   force " + fix(force, 1) + " N" : ""), 10, H - 8);
    // What was drawn, for a test to hold against the plant's truth.
    rig.dataset.angle = String(sample.q2);
    rig.dataset.cart = String(sample.q1);
    rig.dataset.utime = String(sample.utime);
    if (sample.utime !== lastDrawnUtime) {
      lastDrawnUtime = sample.utime;
      stats.drawn.push([sample.utime, sample.q2]);
      if (stats.drawn.length > 2000) stats.drawn.splice(0, stats.drawn.length - 2000);
    }
  }
  let lastDrawnUtime = null;

  // ---- the charts ------------------------------------------------------------------------
  const charts = {};
  function rangeWithSpan(minSpan) {
    return (u, lo, hi) => {
      if (lo === null || hi === null || !Number.isFinite(lo) || !Number.isFinite(hi)) return [-minSpan, minSpan];
      const mid = (lo + hi) / 2, half = Math.max((hi - lo) / 2 * 1.1, minSpan / 2);
      return [mid - half, mid + half];
    };
  }
  function makeChart(el, title, unit, series, minSpan, extraDraw) {
    const opts = {
      title, width: Math.max(300, el.clientWidth), height: 165,
      scales: {x: {time: false}, y: {range: rangeWithSpan(minSpan)}},
      axes: [
        {values: (u, vals) => vals.map((v) => clock(v)), space: 80},
        {label: unit, size: 56},
      ],
      series: [{label: "time", value: (u, v) => clock(v, true)}].concat(series),
      cursor: {sync: {key: "pendulum"}, drag: {x: false, y: false}},
      legend: {live: true},
      hooks: {draw: [(u) => { drawEventLines(u); if (extraDraw) extraDraw(u); }]},
    };
    return new uPlot(opts, [[]].concat(series.map(() => [])), el);
  }
  const stepped = () => uPlot.paths.stepped({align: 1});
  function buildCharts() {
    if (charts.angle || typeof uPlot === "undefined") return;
    charts.angle = makeChart($("chart-angle"), "rod angle (0 upright)", "deg", [
      {label: "angle (card)", stroke: "#1f6feb", width: 1.5},
      {label: "reference", stroke: "#8957e5", dash: [6, 4], width: 1.5, spanGaps: true, paths: stepped()},
      {label: "estimate", stroke: "#57606a", width: 1, spanGaps: true, show: false},
    ], 2);
    charts.cart = makeChart($("chart-cart"), "cart position", "m", [
      {label: "cart (card)", stroke: "#1f6feb", width: 1.5},
      {label: "reference", stroke: "#8957e5", dash: [6, 4], width: 1.5, spanGaps: true, paths: stepped()},
      {label: "estimate", stroke: "#57606a", width: 1, spanGaps: true, show: false},
    ], 0.02, drawTrackLimits);
    charts.force = makeChart($("chart-force"), "force", "N", [
      {label: "commanded", stroke: "#e3882f", width: 1.2, paths: stepped()},
      {label: "feedforward", stroke: "#8957e5", dash: [6, 4], width: 1.5, spanGaps: true, paths: stepped()},
      {label: "drive actual", stroke: "#2da44e", width: 1, spanGaps: true},
    ], 2);
    window.addEventListener("resize", resizeCharts);
  }
  function resizeCharts() {
    for (const [k, u] of Object.entries(charts)) {
      const el = $("chart-" + k);
      u.setSize({width: Math.max(300, el.clientWidth), height: 165});
    }
    state.dirty = true;
  }
  function drawTrackLimits(u) {
    const g = state.meta && state.meta.geometry;
    if (!g) return;
    const ctx = u.ctx;
    ctx.save();
    ctx.strokeStyle = "rgba(207,34,46,.6)";
    ctx.setLineDash([4, 4]);
    for (const y of [-g.track_limit, g.track_limit]) {
      const py = u.valToPos(y, "y", true);
      if (py < u.bbox.top || py > u.bbox.top + u.bbox.height) continue;
      ctx.beginPath(); ctx.moveTo(u.bbox.left, py); ctx.lineTo(u.bbox.left + u.bbox.width, py); ctx.stroke();
    }
    ctx.restore();
  }
  function drawEventLines(u) {
    const lo = u.scales.x.min, hi = u.scales.x.max;
    const ctx = u.ctx;
    ctx.save();
    const inView = store.events.filter((e) => e.kind === "mode" && e.t >= lo && e.t <= hi);
    // Many events in view (a troubled run): faint lines, so that the curves still show.
    ctx.globalAlpha = inView.length > 20 ? 0.25 : 0.8;
    for (const e of inView) {
      const x = u.valToPos(e.t, "x", true);
      // A change of mode across the chart; a change of reason alone as a tick at the top.
      const change = e.from !== e.to;
      ctx.strokeStyle = change ? (MODE_COLORS[e.to_name] || "#888") : "rgba(107,115,131,.7)";
      ctx.lineWidth = 1;
      ctx.beginPath(); ctx.moveTo(x, u.bbox.top);
      ctx.lineTo(x, u.bbox.top + (change ? u.bbox.height : 8 * (window.devicePixelRatio || 1))); ctx.stroke();
    }
    ctx.restore();
  }

  // Rows of several series merged on one time axis (uPlot's aligned data), over [lo, hi] and the
  // row before lo (a stepped reference starts on time). `wrap` series break where the angle
  // crosses ±180° instead of drawing a line across the chart.
  function aligned(inputs, lo, hi) {
    const idx = inputs.map((inp) => {
      let i = 0, j = inp.t.length;
      let a = 0, b = j;
      while (a < b) { const m = (a + b) >> 1; if (inp.t[m] < lo) a = m + 1; else b = m; }
      i = Math.max(0, a - 1);
      return i;
    });
    const x = [], ys = inputs.map(() => []), prev = inputs.map(() => null);
    for (;;) {
      let best = -1, bt = Infinity;
      for (let k = 0; k < inputs.length; k++) {
        const i = idx[k];
        if (i < inputs[k].t.length && inputs[k].t[i] < bt) { bt = inputs[k].t[i]; best = k; }
      }
      if (best < 0 || bt > hi) break;
      x.push(bt);
      for (let k = 0; k < inputs.length; k++) {
        const inp = inputs[k];
        if (idx[k] < inp.t.length && inp.t[idx[k]] === bt) {
          let v = inp.v[idx[k]];
          if (v !== null && inp.scale) v *= inp.scale;
          if (inp.wrap && v !== null && prev[k] !== null && Math.abs(v - prev[k]) > 180) {
            ys[k].push(null);
          } else ys[k].push(v);
          prev[k] = v;
          idx[k]++;
        } else ys[k].push(null);
      }
    }
    return [x].concat(ys);
  }

  function drawCharts(lo, hi) {
    if (!charts.angle) return 0;
    const c = (k, n) => store.col(k, n);
    const series = (k, n, extra) => Object.assign({t: c(k, "t"), v: c(k, n)}, extra || {});
    const sets = {
      angle: [series("q8", "q2", {scale: DEG, wrap: true}), series("ctrl", "xr2", {scale: DEG, wrap: true}),
              series("ctrl", "xe2", {scale: DEG, wrap: true})],
      cart: [series("q8", "q1"), series("ctrl", "xr1"), series("ctrl", "xe1")],
      force: [series("force", "f"), series("ctrl", "u_ff"), series("drive", "fa")],
    };
    let points = 0;
    for (const [k, inputs] of Object.entries(sets)) {
      const data = aligned(inputs, lo, hi);
      points += data[0].length;
      charts[k].batch(() => {
        charts[k].setData(data, false);
        charts[k].setScale("x", {min: lo, max: hi});
      });
    }
    const el = $("charts");
    el.dataset.chartEnd = String(hi);
    el.dataset.chartPoints = String(points);
    return points;
  }

  function drawBand(lo, hi) {
    const cv = $("band");
    const u = charts.angle;
    const dpr = window.devicePixelRatio || 1;
    cv.width = Math.round(cv.clientWidth * dpr);
    cv.height = Math.round(22 * dpr);
    const ctx = cv.getContext("2d");
    ctx.clearRect(0, 0, cv.width, cv.height);
    if (!u) return;
    const left = u.bbox.left, width = u.bbox.width;
    const X = (t) => left + (t - lo) / (hi - lo) * width;
    // Segments: the mode at lo, then every change in view (events, and the status messages).
    const changes = [];
    let m = store.modeAt(lo);
    changes.push([lo, m]);
    const ct = store.col("ctrl", "t"), cm = store.col("ctrl", "mode");
    const evs = store.events.filter((e) => e.kind === "mode" && e.t > lo && e.t <= hi)
      .map((e) => [e.t, e.to]);
    let i = Math.max(0, store.indexAt("ctrl", lo) + 1);
    const fromCtrl = [];
    for (; i < ct.length && ct[i] <= hi; i++) fromCtrl.push([ct[i], cm[i]]);
    for (const ch of evs.concat(fromCtrl).sort((a, b) => a[0] - b[0])) {
      if (ch[1] !== changes[changes.length - 1][1]) changes.push(ch);
    }
    changes.push([hi, null]);
    ctx.font = (11 * dpr) + "px sans-serif";
    ctx.textBaseline = "middle";
    for (let k = 0; k + 1 < changes.length; k++) {
      const [t0, mode] = changes[k], t1 = changes[k + 1][0];
      if (mode === null) continue;
      const name = modeName(mode);
      const x0 = X(t0), x1 = X(t1);
      ctx.fillStyle = MODE_COLORS[name] || "#bbb";
      ctx.fillRect(x0, 0, Math.max(1, x1 - x0), cv.height);
      if (x1 - x0 > 60 * dpr) {
        ctx.fillStyle = "#fff";
        ctx.fillText(name, x0 + 4 * dpr, cv.height / 2);
      }
    }
  }

  // ---- the panels ------------------------------------------------------------------------
  function drawPanels() {
    const st = store.status, m = state.meta;
    const mode = st ? st.mode_name : null;
    const badge = $("mode");
    badge.textContent = mode || "-";
    badge.style.background = MODE_COLORS[mode] || "#e6e8ec";
    badge.style.color = mode ? "#fff" : "";
    $("reason").textContent = st && st.reason ? st.reason : "";
    if (st) {
      setKV($("ctrl-table"), [
        ["mode", st.mode_name, st.mode_name === "FAULT" || st.mode_name === "SAFE" ? "bad" : ""],
        ["reason", st.reason || "-"],
        ["faults active", (st.faults_active || []).join(", ") || "none", (st.faults_active || []).length ? "bad" : ""],
        ["swing-ups / faults", st.swingups + " / " + st.faults],
        ["retries left", st.retries_left],
        ["case, T, N", st.mpc_case + ", " + fix(st.T_pred * 1000, 0) + " ms, " + st.horizon],
        ["u_ff / u_fb / u", fix(st.u_ff, 2) + " / " + fix(st.u_fb, 2) + " / " + fix(st.u, 2) + " N"],
        ["commander", (m && m.commanders[st.commander]) || st.commander],
        ["phase locked", st.phase_locked ? "yes" : "no"],
        ["status at", clock(st.t, true)],
      ]);
      setKV($("loop-table"), [
        ["wake-up latency p99 / max", fix(st.latency_p99_us, 0) + " / " + fix(st.latency_max_us, 0) + " µs"],
        ["compute mean / p99 / max", fix(st.compute_mean_us, 1) + " / " + fix(st.compute_p99_us, 0) + " / " + fix(st.compute_max_us, 0) + " µs"],
        ["overruns", st.overruns, st.overruns > 0 ? "bad" : "ok"],
        ["periods", st.periods],
        ["sample to force p50 / p99", fix(st.sample_to_force_p50_us, 0) + " / " + fix(st.sample_to_force_p99_us, 0) + " µs"],
        ["sample age p99", fix(st.sample_age_p99_us, 0) + " µs"],
        ["allocations in the loop", st.loop_allocations, st.loop_allocations > 0 ? "bad" : "ok"],
        ["page faults in the loop", st.loop_page_faults],
        ["samples lost / stale", st.samples_lost + " / " + st.samples_stale],
        ["malformed / forged / replayed", st.msgs_malformed + " / " + st.msgs_forged + " / " + st.msgs_replayed],
      ]);
    } else {
      setKV($("ctrl-table"), [["status", "no PENDULUM_CTRL yet"]]);
      setKV($("loop-table"), [["figures", "no PENDULUM_CTRL yet"]]);
    }
    const d = store.drive;
    if (d) {
      setKV($("drive-table"), [
        ["CiA 402 state", d.state_name, d.state_name === "OPERATION_ENABLED" ? "ok" : "bad"],
        ["bus state", d.bus_state_name, d.bus_state_name === "ACTIVE" ? "ok" : "bad"],
        ["link", d.link_fault_name, d.link_fault_name === "OK" ? "ok" : "bad"],
        ["statusword / controlword", hex(d.statusword, 4) + " / " + hex(d.controlword, 4)],
        ["torque target / actual", d.torque_target + " / " + d.torque_actual + " ‰"],
        ["force actual", fix(d.force_actual, 2) + " N"],
        ["error code", hex(d.error_code, 4)],
        ["heartbeat age", fix(d.heartbeat_age_us / 1000, 1) + " ms"],
        ["frames tx / rx / bad", d.frames_tx + " / " + d.frames_rx + " / " + d.frames_bad],
        ["EMCY, recoveries", d.emcy_count + ", " + d.recoveries],
      ]);
    } else {
      setKV($("drive-table"), [["drive", "no PENDULUM_DRIVE on this bus (the force goes as the Q8's analog output)"]]);
    }
  }

  function drawEvents() {
    const body = $("events").tBodies[0];
    const rows = [];
    const list = store.events.filter((e) => state.view === "live" && state.follow ? true : e.t <= state.tEnd);
    for (let i = list.length - 1; i >= 0 && rows.length < 300; i--) {
      const e = list[i];
      if (e.kind === "mode") {
        const col = MODE_COLORS[e.to_name] || "#888";
        rows.push('<tr><td class="mono">' + clock(e.t, true) + '</td><td class="mono">' + fix(e.loop_t, 3) +
          '</td><td><span class="swatch" data-color="' + esc(col) + '"></span>' + esc(e.from_name + " → " + e.to_name) +
          (e.faults.length ? " (" + esc(e.faults.join(", ")) + ")" : "") + "</td><td>" + esc(e.reason || "") +
          "</td><td>" + esc(e.command || "") + (e.lost ? " (" + e.lost + " events lost)" : "") + "</td></tr>");
      } else {
        rows.push('<tr class="operator"><td class="mono">' + clock(e.t, true) + "</td><td></td><td>operator command on the bus</td><td>source " +
          esc(e.source_id) + (e.signed ? ", signed" : ", unsigned") + "</td><td>" + esc(e.command) + "</td></tr>");
      }
    }
    body.innerHTML = rows.join("");
    for (const sw of body.querySelectorAll(".swatch")) sw.style.background = sw.dataset.color;
  }

  function drawFooter() {
    const c = store.counts;
    let text = "";
    if (c) {
      const msgs = Object.entries(c.messages).sort().map(([k, v]) => k.replace("PENDULUM_", "") + " " + v).join(", ");
      const bad = Object.values(c.malformed).reduce((a, b) => a + b, 0);
      text = "messages: " + msgs + " · malformed " + bad;
    }
    if (state.view === "live") text += " · updates " + stats.frames + (stats.dropped ? " (" + stats.dropped + " dropped: slow connection)" : "");
    $("counts").textContent = text;
    const m = state.meta;
    $("foxglove").textContent = state.view === "live" && m && m.foxglove_port ?
      "Foxglove: ws://" + location.hostname + ":" + m.foxglove_port : "";
  }

  // ---- the view --------------------------------------------------------------------------
  function currentSample() {
    if (state.view === "live" && state.follow) return store.latest;
    const i = store.indexAt("q8", state.tEnd);
    if (i < 0) return null;
    const r = store.row("q8", i);
    return {q1: r.q1, q2: r.q2, t: r.t, utime: Math.round((store.base + r.t) * 1e6)};
  }
  function refAt(t) {
    const i = store.indexAt("ctrl", t);
    return i >= 0 ? store.row("ctrl", i) : null;
  }
  function forceAt(t) {
    const i = store.indexAt("force", t);
    return i >= 0 ? store.col("force", "f")[i] : null;
  }

  function updateScrub() {
    const r = store.range();
    const sc = $("scrub");
    if (!r || state.tEnd === null) { $("tlabel").textContent = "-"; return; }
    const lo = r[0], hi = r[1];
    sc.value = String(hi > lo ? Math.round((state.tEnd - lo) / (hi - lo) * 1000) : 1000);
    let label = clock(state.tEnd, true);
    if (state.view === "recorded") label += "  (" + fix(state.tEnd - lo, 1) + " of " + fix(hi - lo, 1) + " s)";
    else if (!state.follow) label += "  (" + fix(hi - state.tEnd, 1) + " s back)";
    $("tlabel").textContent = label;
    $("follow").disabled = state.view === "live" && state.follow;
  }

  function frameLoop(now) {
    requestAnimationFrame(frameLoop);
    if (!state.meta) return;
    const newest = store.newest();
    if (state.view === "live" && state.follow && newest !== null) state.tEnd = newest;
    if (state.playing && state.view === "recorded") {
      const r = store.range();
      state.tEnd = Math.min(r[1], state.playFrom.t + (performance.now() - state.playFrom.at) / 1000);
      if (state.tEnd >= r[1]) stopPlay();
      state.dirty = true;
    }
    if (state.tEnd === null) { drawRig(null); return; }
    const sample = currentSample();
    const tNow = sample && state.view === "live" && state.follow ? sample.t : state.tEnd;
    drawRig(sample, refAt(tNow), forceAt(tNow));
    measureLatency();
    // The charts at most 30 times a second, and only when something changed.
    if (state.dirty && now - state.lastChartDraw > 33) {
      state.lastChartDraw = now;
      state.dirty = false;
      const hi = state.tEnd, lo = hi - state.window;
      drawCharts(lo, hi);
      drawBand(lo, hi);
      drawPanels();
      drawEvents();
      drawFooter();
      updateScrub();
    }
    updateConn();
  }

  // Bus-to-page latency: each card sample's utime (its sender's wall clock) to the moment it is
  // drawn here (the same host's clock).
  function measureLatency() {
    if (!state.pendingLatency.length) return;
    const nowMs = performance.timeOrigin + performance.now();
    for (const t of state.pendingLatency) {
      stats.latency_ms.push(nowMs - (store.base + t) * 1000);
    }
    state.pendingLatency = [];
    if (stats.latency_ms.length > KEEP_LATENCIES) stats.latency_ms.splice(0, stats.latency_ms.length - KEEP_LATENCIES);
  }

  // ---- the connection --------------------------------------------------------------------
  function updateConn() {
    const el = $("conn");
    let cls, text;
    if (state.view === "recorded") {
      cls = "conn-recorded"; text = "recorded run " + state.run;
    } else if (!state.connected) {
      cls = "conn-lost";
      const s = Math.max(0, Math.ceil((state.retryAt - performance.now()) / 1000));
      text = state.ws ? "connecting" : "connection lost: reconnecting in " + s + " s";
    } else {
      const quiet = (performance.now() - state.lastFrameAt) / 1000;
      if (quiet > 1.5) { cls = "conn-quiet"; text = "connected, bus quiet for " + Math.floor(quiet) + " s"; }
      else { cls = "conn-live"; text = "live"; }
    }
    if (el.textContent !== text) el.textContent = text;
    el.className = "badge " + cls;
  }

  function applyMeta(msg) {
    const first = !state.meta;
    state.meta = msg;
    state.window = msg.window || 10;
    state.canLogin = !!msg.can_login;
    if (first) {
      buildCharts();
      buildButtons();
    }
    setLogin(msg.login);
  }

  function connect() {
    if (state.view !== "live") return;
    const ws = new WebSocket((location.protocol === "https:" ? "wss://" : "ws://") + location.host + "/ws");
    state.ws = ws;
    ws.onopen = () => { state.connected = true; state.retry = 0; };
    ws.onmessage = (ev) => {
      let msg;
      try { msg = JSON.parse(ev.data); } catch (e) { return; }
      if (msg.type === "hello") {
        applyMeta(msg);
        store.load(msg.snapshot, msg.history);
        state.lastSeq = msg.seq;
        state.lastFrameAt = performance.now();
        state.dirty = true;
      } else if (msg.type === "frame") {
        if (state.lastSeq !== null && msg.seq > state.lastSeq + 1) {
          stats.dropped += msg.seq - state.lastSeq - 1;
        }
        if (state.lastSeq !== null && msg.seq <= state.lastSeq) return;
        state.lastSeq = msg.seq;
        const added = store.append(msg);
        if (added.q8) for (const t of added.q8) state.pendingLatency.push(t);
        if (store.latest) state.pendingLatency.push(store.latest.t);
        stats.frames++;
        state.lastFrameAt = performance.now();
        state.dirty = true;
      }
    };
    ws.onclose = () => {
      if (state.ws !== ws) return;
      state.ws = null;
      state.connected = false;
      if (state.view !== "live") return;
      stats.reconnects++;
      const delay = Math.min(5000, 500 * Math.pow(2, state.retry++));
      state.retryAt = performance.now() + delay;
      setTimeout(connect, delay);
    };
  }
  function disconnect() {
    if (state.ws) { const ws = state.ws; state.ws = null; ws.close(); }
    state.connected = false;
  }

  // ---- login and commands ----------------------------------------------------------------
  function setLogin(on) {
    state.login = !!on;
    $("login-state").textContent = state.login ? "logged in" : (state.canLogin ? "read-only" : "read-only (no login configured)");
    $("login-form").classList.toggle("hidden", state.login || !state.canLogin);
    $("logout").classList.toggle("hidden", !state.login);
    for (const b of $("buttons").querySelectorAll("button")) b.disabled = !state.login || state.view !== "live";
    if (!state.login) $("cmd-result").textContent = state.canLogin ? "log in to command the rig" : "read-only: pendulum-web has no web.token_file";
    else if (/^log in|^read-only/.test($("cmd-result").textContent)) $("cmd-result").textContent = "logged in: each button sends one operator command";
  }

  function buildButtons() {
    const box = $("buttons");
    box.innerHTML = "";
    for (const c of state.meta.commands) {
      const b = document.createElement("button");
      b.className = "cmd cmd-" + c.name;
      b.id = "cmd-" + c.name;
      b.textContent = c.name.toUpperCase().replace("-", " ");
      b.disabled = true;
      b.addEventListener("click", () => sendCommand(c.name));
      box.appendChild(b);
    }
  }

  async function sendCommand(name) {
    const out = $("cmd-result");
    out.textContent = name.toUpperCase() + ": sending...";
    try {
      const r = await fetch("/api/command", {method: "POST", credentials: "same-origin",
        headers: {"Content-Type": "application/json"}, body: JSON.stringify({command: name})});
      const body = await r.json();
      if (r.status === 401) { setLogin(false); out.textContent = name.toUpperCase() + " refused: " + body.error; return; }
      if (!r.ok) { out.textContent = name.toUpperCase() + " refused (" + r.status + "): " + body.error; return; }
      const e = body.event;
      out.textContent = name.toUpperCase() + " sent; " + (e ? "the daemon answered: " + e.from_name + " → " + e.to_name +
        (e.reason ? " (" + e.reason + ")" : "") : "no change of mode answered it within 2 s");
    } catch (err) {
      out.textContent = name.toUpperCase() + ": not sent (" + err.message + ")";
    }
  }

  $("login-form").addEventListener("submit", async (ev) => {
    ev.preventDefault();
    const token = $("token").value;
    const r = await fetch("/api/login", {method: "POST", credentials: "same-origin",
      headers: {"Content-Type": "application/json"}, body: JSON.stringify({token})});
    $("token").value = "";
    if (r.ok) { setLogin(true); $("cmd-result").textContent = "logged in"; }
    else { const b = await r.json(); $("cmd-result").textContent = "login refused: " + b.error; }
  });
  $("logout").addEventListener("click", async () => {
    await fetch("/api/logout", {method: "POST", credentials: "same-origin"});
    setLogin(false);
  });

  // ---- recorded runs ---------------------------------------------------------------------
  async function listRuns() {
    if (state.meta && !state.meta.runs) return;
    try {
      const r = await fetch("/api/runs");
      if (!r.ok) return;
      const {runs} = await r.json();
      const sel = $("source");
      const keep = sel.value;
      sel.innerHTML = '<option value="">live</option>';
      for (const run of runs) {
        const o = document.createElement("option");
        o.value = run.name;
        const s = run.summary || {};
        o.textContent = "run " + run.name + (run.live ? " (recording)" : s.sim_seconds ? " (" + fix(s.sim_seconds, 0) + " s" +
          (s.ok === false ? ", not balanced" : "") + ")" : "");
        o.disabled = !!run.live;
        sel.appendChild(o);
        run.files && (state.filesByRun = state.filesByRun || {}, state.filesByRun[run.name] = run.files);
      }
      sel.value = [...sel.options].some((o) => o.value === keep) ? keep : "";
    } catch (e) { /* the list comes again at the next refresh */ }
  }

  async function openRun(name) {
    stopPlay();
    disconnect();
    state.view = "recorded";
    state.run = name;
    $("conn").textContent = "loading run " + name;
    const r = await fetch("/api/runs/" + encodeURIComponent(name));
    if (!r.ok) { $("conn").textContent = "no run " + name; return; }
    const snap = await r.json();
    if (!state.meta) {
      const info = await (await fetch("/api/info")).json();
      applyMeta(info);
    }
    state.meta = Object.assign({}, state.meta, {geometry: snap.geometry});
    store.load(snap, null);
    const range = store.range();
    state.follow = false;
    state.tEnd = range ? Math.min(range[1], range[0] + state.window) : null;
    $("play").classList.remove("hidden");
    $("follow").textContent = "end";
    setLogin(state.login);
    const files = (state.filesByRun && state.filesByRun[name]) || [];
    $("files").innerHTML = files.map((f) => '<a href="/runs/' + encodeURIComponent(name) + "/" + f + '">' + f + "</a>").join("");
    state.dirty = true;
  }

  async function openLive() {
    stopPlay();
    state.view = "live";
    state.run = null;
    state.follow = true;
    $("play").classList.add("hidden");
    $("follow").textContent = "live";
    $("files").innerHTML = "";
    store.reset(null, null);
    state.lastSeq = null;
    setLogin(state.login);
    connect();
  }

  function stopPlay() { state.playing = false; $("play").textContent = "play"; }

  $("source").addEventListener("change", () => {
    const v = $("source").value;
    location.hash = v ? "run=" + encodeURIComponent(v) : "";
  });
  window.addEventListener("hashchange", route);
  function route() {
    const m = /^#run=(.+)$/.exec(location.hash);
    const name = m ? decodeURIComponent(m[1]) : "";
    $("source").value = name;
    if (name) openRun(name); else if (state.view !== "live" || !state.ws) openLive();
  }

  $("scrub").addEventListener("input", () => {
    const r = store.range();
    if (!r) return;
    const v = Number($("scrub").value) / 1000;
    state.tEnd = r[0] + v * (r[1] - r[0]);
    state.follow = state.view === "live" && v >= 0.999;
    stopPlay();
    state.dirty = true;
  });
  $("follow").addEventListener("click", () => {
    if (state.view === "live") state.follow = true;
    else { const r = store.range(); if (r) state.tEnd = r[1]; }
    state.dirty = true;
  });
  $("play").addEventListener("click", () => {
    if (state.playing) { stopPlay(); return; }
    const r = store.range();
    if (!r) return;
    if (state.tEnd >= r[1]) state.tEnd = r[0] + Math.min(state.window, r[1] - r[0]);
    state.playing = true;
    state.playFrom = {t: state.tEnd, at: performance.now()};
    $("play").textContent = "pause";
  });
  // Wheel over the charts scrolls back in time (and forward again).
  $("charts").addEventListener("wheel", (ev) => {
    const r = store.range();
    if (!r || state.tEnd === null) return;
    ev.preventDefault();
    const step = (ev.deltaY + ev.deltaX) / 100 * state.window * 0.1;
    state.tEnd = Math.max(r[0] + Math.min(state.window, r[1] - r[0]), Math.min(r[1], state.tEnd + step));
    state.follow = state.view === "live" && state.tEnd >= r[1];
    state.dirty = true;
  }, {passive: false});

  async function init() {
    try {
      const s = await (await fetch("/api/session")).json();
      state.canLogin = s.can_login;
      setLogin(s.login);
    } catch (e) { /* the hello says it again */ }
    listRuns();
    setInterval(listRuns, 10000);
    route();
    requestAnimationFrame(frameLoop);
  }
  init();
})();
