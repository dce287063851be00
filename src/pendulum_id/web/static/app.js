// pendulum-id live view: the virtual pendulum, the angle chart and the parameter panel,
// fed by the WebSocket at /ws. No libraries, nothing loaded from elsewhere.
"use strict";
(function () {
  const WINDOW_S = 10;            // seconds of course on the chart
  const AHEAD_S = 2;              // seconds of predicted course drawn ahead of now
  const MODE_NAMES = {
    "-1": "held still (angle by eq. 1)",
    "0": "0 — identifying (amplitudes only)",
    "1": "1 — predicted from each amplitude",
    "2": "2 — frozen parameters (Table 1)",
    "3": "stopped (resting angle)",
  };
  const MODE_COLOURS = {"-1": "#ececec", "0": "#f8ebc8", "1": "#e0f1dc", "2": "#dbe8f6",
                        "3": "#efe0f6"};
  const BLUE = "#1f5fa8", GHOST = "rgba(230, 120, 30, 0.45)", GHOST_LINE = "#e6781e",
        RED = "#c0392b", GRID = "#e3e7ee", MUTED = "#5a6475";

  // State, exposed for tests and curious users (window.pendulumView in the console).
  const view = window.pendulumView = {
    connected: false, frames: 0, messages: 0, rate: 0, draws: 0,
    points: [], last: null, info: {}, final: null, note: null,
    settledT: null, // the time of the last settled row received (the course up to it is final)
    drawn: {},      // where the chart drew the course's end, the mark, the ghost's start
  };
  const arrivals = [];
  let dirty = true;

  const $ = (id) => document.getElementById(id);
  const finite = (x) => typeof x === "number" && isFinite(x);
  const fmt = (x, d) => (finite(x) ? x.toFixed(d) : "–");
  // a standard error for the unit cell: "± 1.2e-5 s" (the unit alone without one)
  const withSe = (se, unit) => (finite(se) && se > 0 ? `± ${se.toPrecision(2)} ${unit}` : unit);

  // ------------------------------------------------------------------ messages
  function addPoint(t, phi, mode) {
    if (!finite(t)) return;
    const pts = view.points;
    if (pts.length && t <= pts[pts.length - 1][0]) return;   // already have it
    pts.push([t, finite(phi) ? phi : null, mode]);
  }

  function trim() {
    const pts = view.points;
    if (!pts.length) return;
    const horizon = pts[pts.length - 1][0] - 1.5 * WINDOW_S;
    let k = 0;
    while (k < pts.length && pts[k][0] < horizon) k++;
    if (k) pts.splice(0, k);
  }

  function handle(m) {
    view.frames++;
    if (m.event === "hello") {
      view.info = m;
      view.points = [];
      view.last = null;
      view.final = null;
      view.note = null;
      view.settledT = null;
      const speed = finite(m.speed) ? ` · speed ×${m.speed}` : "";
      const method = m.method ? ` · method ${m.method}` : "";
      $("source").textContent = m.source ? `${m.kind || ""} ${m.source}${speed}${method}` : "";
    } else if (m.event === "history") {
      for (const p of m.points) addPoint(p[0], p[1], p[2]);
      trim();
    } else if (m.event === "course") {
      // the final result's course: it replaces what was drawn from its first point on
      const first = m.points.length ? m.points[0][0] : Infinity;
      view.points = view.points.filter((p) => p[0] < first);
      for (const p of m.points) addPoint(p[0], p[1], p[2]);
      trim();
    } else if (m.event === "settled") {
      // rows given again once a period old: they replace what was drawn over their times
      if (m.points.length) {
        const lo = m.points[0][0], hi = m.points[m.points.length - 1][0];
        const later = view.points.filter((p) => p[0] > hi);
        view.points = view.points.filter((p) => p[0] < lo);
        for (const p of m.points) addPoint(p[0], p[1], p[2]);
        for (const p of later) addPoint(p[0], p[1], p[2]);
        view.settledT = hi;
        trim();
      }
    } else if (m.event === "note") {
      view.note = m.text;
    } else if (m.event === "done") {
      view.final = m;
      view.note = null;
    } else if (m.event === undefined) {
      if (m.trail) for (const p of m.trail) addPoint(p[0], p[1], p[2]);
      addPoint(m.t, m.phi_deg, m.mode);
      view.last = m;
      view.messages++;
      arrivals.push(performance.now());
      trim();
    }
    dirty = true;
  }

  function connect() {
    const scheme = location.protocol === "https:" ? "wss://" : "ws://";
    const ws = new WebSocket(scheme + location.host + "/ws");
    ws.onopen = () => {
      view.connected = true;
      $("conn").textContent = "connected";
      $("conn").className = "conn on";
    };
    ws.onmessage = (ev) => {
      try {
        handle(JSON.parse(ev.data));
      } catch (err) {
        console.error("pendulum-id: bad message", err);
      }
    };
    ws.onclose = () => {
      view.connected = false;
      $("conn").textContent = "disconnected — retrying";
      $("conn").className = "conn off";
      setTimeout(connect, 1000);
    };
  }

  setInterval(() => {
    const now = performance.now();
    while (arrivals.length && arrivals[0] < now - 1000) arrivals.shift();
    view.rate = arrivals.length;
    $("p-rate").textContent = String(view.rate);
  }, 250);

  // ------------------------------------------------------------------ the model
  // The course's own latest turning point (course_turn_t, course_turn_deg) and the model it
  // follows from there, phi = A exp(delta tau) cos(omega1 tau), tau = t - t_turn: the method
  // sends them with every row, so the mark and the predicted course lie on the course drawn,
  // whichever method made it.
  function turn(m) {
    if (!m || (m.mode !== 1 && m.mode !== 2)) return null;
    if (!finite(m.course_turn_t) || !finite(m.course_turn_deg)) return null;
    return {t: m.course_turn_t, deg: m.course_turn_deg};
  }

  function predicted(m, t) {
    const p = turn(m);
    if (!p || !finite(m.course_omega1_rad_s)) return null;
    const tau = t - p.t;
    const d = finite(m.course_delta_per_s) ? m.course_delta_per_s : 0;
    return p.deg * Math.exp(d * tau) * Math.cos(m.course_omega1_rad_s * tau);
  }

  function nextAmplitude(m) {
    const p = turn(m);
    if (!p || !finite(m.course_omega1_rad_s)) return null;
    const d = finite(m.course_delta_per_s) ? m.course_delta_per_s : 0;
    return -p.deg * Math.exp(d * Math.PI / m.course_omega1_rad_s);
  }

  // ------------------------------------------------------------------ drawing
  function fitCanvas(c) {
    const dpr = window.devicePixelRatio || 1;
    const w = Math.round(c.clientWidth * dpr), h = Math.round(c.clientHeight * dpr);
    if (w > 0 && h > 0 && (c.width !== w || c.height !== h)) {
      c.width = w;
      c.height = h;
    }
    const ctx = c.getContext("2d");
    ctx.setTransform(dpr, 0, 0, dpr, 0, 0);
    return {ctx, W: c.width / dpr, H: c.height / dpr};
  }

  // phi > 0 is a deflection to the left (counterclockwise seen from the front).
  const polar = (px, py, r, deg) => {
    const a = deg * Math.PI / 180;
    return [px - r * Math.sin(a), py + r * Math.cos(a)];
  };

  function arm(ctx, px, py, L, deg, colour, width, bob) {
    const [x, y] = polar(px, py, L, deg);
    ctx.strokeStyle = colour;
    ctx.lineWidth = width;
    ctx.lineCap = "round";
    ctx.beginPath();
    ctx.moveTo(px, py);
    ctx.lineTo(x, y);
    ctx.stroke();
    ctx.fillStyle = colour;
    ctx.beginPath();
    ctx.arc(x, y, bob, 0, 2 * Math.PI);
    ctx.fill();
  }

  function drawPendulum() {
    const {ctx, W, H} = fitCanvas($("pendulum"));
    ctx.clearRect(0, 0, W, H);
    const SCALE = 45;                 // the scale reaches +-45 deg
    const px = W / 2, py = 46;
    const reach = (W / 2 - 24) / Math.sin(SCALE * Math.PI / 180) - 46;   // labels inside
    const L = Math.max(60, Math.min(H - py - 70, reach));
    const m = view.last;
    // support
    ctx.fillStyle = "#8a94a6";
    ctx.fillRect(px - 70, py - 16, 140, 8);
    ctx.strokeStyle = "#8a94a6";
    ctx.lineWidth = 1;
    for (let x = px - 66; x < px + 70; x += 10) {
      ctx.beginPath();
      ctx.moveTo(x, py - 16);
      ctx.lineTo(x + 8, py - 26);
      ctx.stroke();
    }
    // scale: ticks every 5 deg, labels every 15 deg
    ctx.font = "11px system-ui, sans-serif";
    ctx.textAlign = "center";
    for (let d = -SCALE; d <= SCALE; d += 5) {
      const [x0, y0] = polar(px, py, L + 22, d);
      const [x1, y1] = polar(px, py, L + (d % 15 === 0 ? 34 : 28), d);
      ctx.strokeStyle = "#b8c0cc";
      ctx.beginPath();
      ctx.moveTo(x0, y0);
      ctx.lineTo(x1, y1);
      ctx.stroke();
      if (d % 15 === 0) {
        const [xl, yl] = polar(px, py, L + 46, d);
        ctx.fillStyle = MUTED;
        ctx.fillText(`${d}°`, xl, yl + 4);
      }
    }
    // the current swing range
    const swing = turn(m);
    if (swing) {
      const a = Math.abs(swing.deg) * Math.PI / 180;
      ctx.strokeStyle = "#c9d3e0";
      ctx.setLineDash([4, 4]);
      ctx.lineWidth = 1.5;
      ctx.beginPath();
      ctx.arc(px, py, L, Math.PI / 2 - a, Math.PI / 2 + a);
      ctx.stroke();
      ctx.setLineDash([]);
    }
    // vertical reference
    ctx.strokeStyle = "#e3e7ee";
    ctx.lineWidth = 1;
    ctx.beginPath();
    ctx.moveTo(px, py);
    ctx.lineTo(px, py + L + 20);
    ctx.stroke();
    if (m) {
      const next = nextAmplitude(m);
      if (next !== null) {
        const [x0, y0] = polar(px, py, L - 26, next);
        const [x1, y1] = polar(px, py, L + 26, next);
        ctx.strokeStyle = RED;
        ctx.lineWidth = 3;
        ctx.beginPath();
        ctx.moveTo(x0, y0);
        ctx.lineTo(x1, y1);
        ctx.stroke();
      }
      const ghost = predicted(m, m.t);
      if (ghost !== null) arm(ctx, px, py, L, ghost, GHOST, 12, 22);
      if (finite(m.phi_deg)) {
        arm(ctx, px, py, L, m.phi_deg, BLUE, 6, 17);
      } else {
        ctx.fillStyle = MUTED;
        ctx.font = "14px system-ui, sans-serif";
        ctx.fillText("identifying the first period…", px, py + L / 2);
      }
    }
    ctx.fillStyle = "#3b4350";
    ctx.beginPath();
    ctx.arc(px, py, 6, 0, 2 * Math.PI);
    ctx.fill();
    ctx.textAlign = "left";
    ctx.font = "15px system-ui, sans-serif";
    ctx.fillStyle = "#1d2430";
    ctx.fillText(m ? `φ = ${fmt(m.phi_deg, 1)}°` : "φ = –", 10, H - 14);
    ctx.textAlign = "right";
    ctx.fillText(m ? `t = ${fmt(m.t, 2)} s` : "", W - 10, H - 14);
  }

  function niceStep(range, n) {
    const raw = range / n, p = Math.pow(10, Math.floor(Math.log10(raw)));
    for (const f of [1, 2, 5, 10]) if (f * p >= raw) return f * p;
    return 10 * p;
  }

  const LEGEND = ["φ, estimated", "predicted course", "last amplitude of φ", "held still",
                  "mode 0", "mode 1", "mode 2", "stopped"];
  const entryWidth = (ctx, text) => 28 + ctx.measureText(text).width + 14;

  // rows the legend takes below a narrow chart with every entry in it
  function legendRows(ctx, W) {
    ctx.font = "11px system-ui, sans-serif";
    let rows = 1, x = 8;
    for (const text of LEGEND) {
      const w = entryWidth(ctx, text);
      if (x > 8 && x + w > W - 8) {
        rows++;
        x = 8;
      }
      x += w;
    }
    return rows;
  }

  function drawChart() {
    const {ctx, W, H} = fitCanvas($("chart"));
    ctx.clearRect(0, 0, W, H);
    // wide: the legend in a column right of the plot; narrow (a phone): in rows below it,
    // as many as all its entries could take
    const narrow = W < 560;
    const left = narrow ? 46 : 58, right = narrow ? 12 : 190, top = 12;
    const bottom = narrow ? 40 + legendRows(ctx, W) * 18 : 36;
    const pw = W - left - right, ph = H - top - bottom;
    const pts = view.points, m = view.last;
    const tNow = pts.length ? pts[pts.length - 1][0] : 0;
    const t0 = tNow - WINDOW_S, t1 = tNow + AHEAD_S;
    let ymax = 5;
    for (const p of pts) if (p[0] >= t0 && p[1] !== null) ymax = Math.max(ymax, Math.abs(p[1]));
    if (turn(m)) ymax = Math.max(ymax, Math.abs(turn(m).deg));
    const ystep = niceStep(2 * ymax * 1.1, 6);
    ymax = Math.ceil(ymax * 1.1 / ystep) * ystep;
    const X = (t) => left + (t - t0) / (t1 - t0) * pw;
    const Y = (v) => top + (1 - (v + ymax) / (2 * ymax)) * ph;
    // mode bands
    const seen = new Set();
    let runStart = null, runMode = null;
    const band = (a, b, mode) => {
      const xa = Math.max(left, X(a)), xb = Math.min(left + pw, X(b));
      if (xb > xa) {
        ctx.fillStyle = MODE_COLOURS[String(mode)] || "#eee";
        ctx.fillRect(xa, top, xb - xa, ph);
        seen.add(String(mode));
      }
    };
    for (const p of pts) {
      if (p[2] !== runMode) {
        if (runStart !== null) band(runStart, p[0], runMode);
        runStart = p[0];
        runMode = p[2];
      }
    }
    if (runStart !== null) band(runStart, tNow, runMode);
    // grid and ticks
    ctx.strokeStyle = GRID;
    ctx.fillStyle = MUTED;
    ctx.lineWidth = 1;
    ctx.font = "11px system-ui, sans-serif";
    ctx.textAlign = "right";
    for (let v = -ymax; v <= ymax + 1e-9; v += ystep) {
      ctx.beginPath();
      ctx.moveTo(left, Y(v));
      ctx.lineTo(left + pw, Y(v));
      ctx.stroke();
      ctx.fillText(String(Math.round(v * 100) / 100), left - 6, Y(v) + 4);
    }
    ctx.textAlign = "center";
    const xstep = niceStep(t1 - t0, 8);
    for (let t = Math.ceil(t0 / xstep) * xstep; t <= t1; t += xstep) {
      ctx.beginPath();
      ctx.moveTo(X(t), top);
      ctx.lineTo(X(t), top + ph);
      ctx.stroke();
      ctx.fillText(String(Math.round(t * 10) / 10), X(t), top + ph + 14);
    }
    ctx.strokeStyle = "#9aa3b2";
    ctx.strokeRect(left, top, pw, ph);
    ctx.fillStyle = "#1d2430";
    ctx.font = "12px system-ui, sans-serif";
    ctx.fillText("t [s]", left + pw / 2, top + ph + 32);
    ctx.save();
    ctx.translate(14, top + ph / 2);
    ctx.rotate(-Math.PI / 2);
    ctx.fillText("φ [deg]  (> 0: left)", 0, 0);
    ctx.restore();
    // now
    ctx.strokeStyle = "#7b8494";
    ctx.setLineDash([2, 3]);
    ctx.beginPath();
    ctx.moveTo(X(tNow), top);
    ctx.lineTo(X(tNow), top + ph);
    ctx.stroke();
    ctx.setLineDash([]);
    ctx.save();
    ctx.beginPath();
    ctx.rect(left, top, pw, ph);
    ctx.clip();
    const at = (t, v) => [X(t), Y(v)];
    const end = pts.length ? pts[pts.length - 1] : null;
    view.drawn = {courseEnd: end && end[1] !== null ? at(end[0], end[1]) : null,
                  ghostStart: m && predicted(m, tNow) !== null ? at(tNow, predicted(m, tNow))
                    : null,
                  mark: turn(m) && turn(m).t >= t0 ? at(turn(m).t, turn(m).deg) : null};
    // the predicted course ahead of now
    if (m && predicted(m, tNow) !== null) {
      ctx.strokeStyle = GHOST_LINE;
      ctx.lineWidth = 2;
      ctx.setLineDash([6, 4]);
      ctx.beginPath();
      for (let k = 0; k <= 80; k++) {
        const t = tNow + AHEAD_S * k / 80;
        const v = predicted(m, t);
        if (k === 0) ctx.moveTo(X(t), Y(v)); else ctx.lineTo(X(t), Y(v));
      }
      ctx.stroke();
      ctx.setLineDash([]);
    }
    // the angle course
    ctx.strokeStyle = BLUE;
    ctx.lineWidth = 2;
    ctx.beginPath();
    let pen = false;
    for (const p of pts) {
      if (p[0] < t0 - 0.1 || p[1] === null) {
        pen = false;
        continue;
      }
      if (pen) ctx.lineTo(X(p[0]), Y(p[1])); else ctx.moveTo(X(p[0]), Y(p[1]));
      pen = true;
    }
    ctx.stroke();
    const mark = turn(m);
    if (mark && mark.t >= t0) {
      ctx.fillStyle = RED;
      ctx.beginPath();
      ctx.arc(X(mark.t), Y(mark.deg), 4, 0, 2 * Math.PI);
      ctx.fill();
    }
    ctx.restore();
    // legend
    const x0 = narrow ? 8 : left + pw + 14;
    let lx = x0, ly = narrow ? top + ph + 40 : top + 6;
    const entry = (draw, text) => {
      ctx.font = "11px system-ui, sans-serif";
      const width = entryWidth(ctx, text);
      if (narrow && lx > x0 && lx + width > W - 8) {     // the next row
        lx = x0;
        ly += 18;
      }
      draw(lx, ly + 6);
      ctx.fillStyle = "#1d2430";
      ctx.textAlign = "left";
      ctx.font = "11px system-ui, sans-serif";
      ctx.fillText(text, lx + 28, ly + 10);
      if (narrow) lx += width; else ly += 18;
    };
    const line = (colour, dash) => (x, y) => {
      ctx.strokeStyle = colour;
      ctx.lineWidth = 2;
      ctx.setLineDash(dash);
      ctx.beginPath();
      ctx.moveTo(x, y);
      ctx.lineTo(x + 22, y);
      ctx.stroke();
      ctx.setLineDash([]);
    };
    entry(line(BLUE, []), LEGEND[0]);
    entry(line(GHOST_LINE, [6, 4]), LEGEND[1]);
    entry((x, y) => {
      ctx.fillStyle = RED;
      ctx.beginPath();
      ctx.arc(x + 11, y, 4, 0, 2 * Math.PI);
      ctx.fill();
    }, LEGEND[2]);
    for (const mode of ["-1", "0", "1", "2", "3"]) {
      if (!seen.has(mode)) continue;
      entry((x, y) => {
        ctx.fillStyle = MODE_COLOURS[mode];
        ctx.fillRect(x, y - 6, 22, 12);
        ctx.strokeStyle = "#c9d0da";
        ctx.lineWidth = 1;
        ctx.strokeRect(x, y - 6, 22, 12);
      }, mode === "-1" || mode === "3" ? MODE_NAMES[mode].split(" (")[0] : `mode ${mode}`);
    }
  }

  function updatePanel() {
    const m = view.last, f = view.final;
    $("p-t").textContent = m ? fmt(m.t, 2) : "–";
    $("p-phi").textContent = m ? fmt(m.phi_deg, 2) : "–";
    $("p-omega").textContent = m ? fmt(m.omega_rad_s, 3) : "–";
    $("p-mode").textContent = m ? (MODE_NAMES[String(m.mode)] || String(m.mode)) : "–";
    const fin = f && !f.error ? f : null;
    const src = fin || m;
    $("p-amp").textContent = src ? fmt(src.amplitude_deg, 2) : "–";
    $("p-period").textContent = src ? fmt(src.period_s, 5) : "–";
    $("p-omega1").textContent = src ? fmt(src.omega1_rad_s, 4) : "–";
    $("p-delta").textContent = src ? fmt(src.delta_per_s, 5) : "–";
    $("u-period").textContent = withSe(fin && fin.period_se_s, "s");
    $("u-omega1").textContent = withSe(fin && fin.omega1_se_rad_s, "rad/s");
    $("u-delta").textContent = withSe(fin && fin.delta_se_per_s, "1/s");
    // the improved method's model, once its final result is in
    const model = !!(fin && (finite(fin.T0_s) || fin.damping_law));
    for (const row of document.querySelectorAll("#params tr.model")) row.hidden = !model;
    if (model) {
      $("p-T0").textContent = fmt(fin.T0_s, 5);
      $("u-T0").textContent = withSe(fin.T0_se_s, "s");
      $("p-Leq").textContent = fmt(fin.L_eq_m, 4);
      $("u-Leq").textContent = withSe(fin.L_eq_se_m, "m");
      $("p-law").textContent = fin.damping_law || "–";
    }
    const improved = (fin && fin.method === "improved") || view.info.method === "improved";
    const status = $("status");
    if (f && f.error) {
      status.textContent = f.error;
      status.className = "status";
    } else if (f) {
      $("p-note").textContent = improved
        ? "T, ω₁, δ: the improved method's final result (Table 2, average of left and "
          + "right, ± standard error)."
        : "T, ω₁, δ: the final result (Table 2, average of left and right).";
      status.textContent = `finished: ${f.amplitudes} amplitudes` +
        (finite(f.stop_t) ? `, stopped at ${fmt(f.stop_t, 2)} s` : "");
      status.className = "status final";
    } else if (m || view.note) {
      $("p-note").textContent = improved
        ? "T, ω₁, δ: provisional moving averages (the smoothed paper pass); the improved "
          + "method's fit follows at the end."
        : "T, ω₁, δ: moving averages over the periods so far.";
      status.textContent = view.note || "running";
      status.className = "status";
    }
  }

  function frame() {
    if (dirty) {
      dirty = false;
      drawPendulum();
      drawChart();
      updatePanel();
      view.draws++;
    }
    requestAnimationFrame(frame);
  }

  window.addEventListener("resize", () => { dirty = true; });   // canvases follow the page
  connect();
  requestAnimationFrame(frame);
})();
