// The web faceplate: /api/state once, then server-sent events; no page reload.
"use strict";
(function () {
  const meta = (n) => document.querySelector(`meta[name="${n}"]`).content;
  const LOOP = meta("hmi-loop"), CSRF = meta("hmi-csrf"), ROLE = meta("hmi-role");
  const STALE_S = parseFloat(meta("hmi-stale-s")) || 5;
  const $ = (id) => document.getElementById(id);
  const trend = [];          // rows [t, PV, SP, CV, band_lo, band_hi]
  let state = null, info = null, infoVersion = null, units = { pv: "", cv: "" };
  // the link to the runtime: "live" (updates arriving), "stale" (none for STALE_S s, or
  // the server unreachable), "stopped" (the runtime ended: how and when)
  let lastSeen = null, lastWall = null, stopped = null, linkUp = false, es = null;
  const MAX_TREND = 20000;

  const fmt = (v, d = 4) => (v === null || v === undefined || Number.isNaN(v)) ? "–"
    : (typeof v === "number" ? Number(v.toPrecision(d)).toString() : String(v));

  async function loadState() {
    const r = await fetch(`/api/state?loop=${encodeURIComponent(LOOP)}`, { credentials: "same-origin" });
    if (r.status === 401) { location.href = "/login"; return; }
    const body = await r.json();
    units = body.units;
    info = body.info; infoVersion = info ? info.version : null;
    trend.length = 0;
    for (const row of body.trend.rows) trend.push(row);
    if (body.state) state = body.state;
    if (body.wall) seen(body.wall, body.now);
    if (body.stopped) stop(body.stopped);
    render();
  }

  const clock = (wall) => new Date(wall * 1000).toLocaleTimeString();
  // the age of an update by the server's clock (the runtime's machine): none of the
  // browser's own clock skew
  function seen(wall, now) {
    lastSeen = Date.now() - 1000 * Math.max(0, (now || wall) - wall); lastWall = wall; showLink();
  }

  function stop(info) {
    stopped = info;
    if (es) { es.close(); es = null; }
    showLink(); render();
  }

  function showLink() {
    const el = $("link");
    let cls, text;
    if (stopped) {
      cls = "stopped";
      const at = stopped.wall ? clock(stopped.wall) : "?";
      const t = stopped.t === null || stopped.t === undefined ? "" : `, t = ${fmt(stopped.t, 6)} s`;
      text = `stopped at ${at}${t}: ${stopped.reason}`;
    } else if (lastSeen === null) {
      cls = "connecting"; text = linkUp ? "live: waiting for the first update" : "connecting…";
    } else {
      const age = (Date.now() - lastSeen) / 1000;
      if (linkUp && age <= STALE_S) { cls = "live"; text = "live"; }
      else {
        cls = "stale";
        text = `stale: no update for ${Math.round(age)} s (last at ${clock(lastWall)})`
          + (linkUp ? "" : ", server unreachable");
      }
    }
    el.className = "link " + cls; el.dataset.state = cls; el.textContent = text;
  }
  setInterval(showLink, 1000);

  function connect() {
    if (stopped) return;
    es = new EventSource(`/api/events?loop=${encodeURIComponent(LOOP)}`);
    es.onopen = () => { linkUp = true; showLink(); };
    es.onerror = () => { linkUp = false; showLink(); };
    es.onmessage = (ev) => {
      const msg = JSON.parse(ev.data);
      if (msg.wall) seen(msg.wall, msg.now);
      if (msg.stopped) { if (msg.state) state = msg.state; stop(msg.stopped); return; }
      if (!msg.state) return;
      state = msg.state;
      const last = trend.length ? trend[trend.length - 1][0] : -Infinity;
      if (state.t !== null && state.t > last) {
        trend.push([state.t, state.PV, state.SP, state.CV, state.band_lo, state.band_hi]);
        if (trend.length > MAX_TREND) trend.shift();
      }
      if (msg.info_version !== infoVersion) { loadState(); return; }
      render();
    };
  }

  async function command(name, value) {
    const r = await fetch("/api/command", {
      method: "POST", credentials: "same-origin",
      headers: { "Content-Type": "application/json", "X-CSRF-Token": CSRF },
      body: JSON.stringify({ loop: LOOP, name: name, value: value === undefined ? true : value }),
    });
    let body = { ok: false, reason: "" };
    try { body = await r.json(); } catch (e) { body.reason = (await r.text().catch(() => "")) || r.statusText; }
    const m = $("msg");
    m.className = "msg " + (body.ok ? "ok" : "err");
    m.dataset.status = r.status;
    m.textContent = body.ok ? `${name}: done` : `${name} refused (HTTP ${r.status}): ${body.reason}`;
  }

  function render() {
    if (!state) return;
    $("state").textContent = state.state; $("step").textContent = state.step || "";
    $("phase").textContent = state.phase || "–"; $("mode").textContent = state.mode;
    $("t").textContent = fmt(state.t, 6);
    $("trend-count").textContent = trend.length;
    for (const k of ["PV", "SP", "CV"]) $("v-" + k).textContent =
      fmt(state[k]) + " " + (k === "CV" ? units.cv : units.pv);
    $("pv-unit").textContent = units.pv;
    for (const k of ["K", "Ti", "Td", "b"]) {
      $("cur-" + k).textContent = fmt(state[k]);
      $("old-" + k).textContent = info && info.old ? fmt(info.old[k]) : "–";
      const sug = info && info.suggestion ? info.suggestion[k] : undefined;
      $("sug-" + k).textContent = fmt(sug);
    }
    $("sug-Ms").textContent = fmt(state.suggested_Ms, 3);
    $("sug-unc").textContent = state.uncertainty === null ? "–"
      : `${fmt(100 * state.uncertainty, 3)} %`;
    $("method").textContent = info && info.method ? `${info.method} on the ${info.best} model` : "";
    const p = state.progress;
    $("progress").value = p === null ? 0 : p;
    if (state.state === "AUTOTUNE") {
      const rem = state.remaining_s;
      $("progress-text").textContent = `elapsed ${fmt(state.elapsed_s, 4)} s, ` + (rem === null
        ? "end not predicted yet" : `predicted end in ${fmt(rem, 3)} s (t = ${fmt(state.t + rem, 5)} s)`);
    } else if (state.waiting === "accept") {
      $("progress-text").textContent = `suggestion waits for Accept/Reject (${fmt(state.confirm_left_s, 3)} s left)`;
    } else {
      $("progress-text").textContent = state.waiting === "start" ? "waiting for Start" : "no experiment running";
    }
    const operator = ROLE === "operator" && !stopped;
    $("btn-start").disabled = !operator || state.waiting !== "start";
    $("btn-abort").disabled = !operator || state.state !== "AUTOTUNE";
    $("btn-accept").disabled = !operator || state.waiting !== "accept";
    $("btn-reject").disabled = !operator || state.waiting !== "accept";
    scheduleDraw();
    const notes = $("notes"); notes.textContent = "";
    const folded = [];
    for (const m of Object.values((info && info.models) || {}))
      if (m && m.bode && m.bode.folded) folded.push(...m.bode.folded);
    for (const n of [...((info && info.notes) || []), ...folded]) {
      const li = document.createElement("li"); li.textContent = n; notes.appendChild(li);
    }
  }

  // Canvases are redrawn at most twice a second (the text fields at every message): a
  // browser on the PLC's own machine must not take its CPU.
  let drawPending = false, lastDraw = 0, lastBodeVersion = undefined;
  function scheduleDraw() {
    if (drawPending) return;
    drawPending = true;
    setTimeout(() => {
      drawPending = false; lastDraw = Date.now(); drawTrend();
      if (infoVersion !== lastBodeVersion) { lastBodeVersion = infoVersion; drawBode(); }
    }, Math.max(0, 500 - (Date.now() - lastDraw)));
  }

  function decimated(rows, n) {   // at most ~n rows for drawing, the last one always kept
    if (rows.length <= n) return rows;
    const step = rows.length / n, out = [];
    for (let i = 0; i < n; i++) out.push(rows[Math.floor(i * step)]);
    out.push(rows[rows.length - 1]);
    return out;
  }

  function axes(ctx, w, h, pad) {
    ctx.clearRect(0, 0, w, h); ctx.strokeStyle = "#999"; ctx.lineWidth = 1;
    ctx.strokeRect(pad.l, pad.t, w - pad.l - pad.r, h - pad.t - pad.b);
    ctx.fillStyle = "#333"; ctx.font = "12px sans-serif";
  }

  function range(vals) {
    let lo = Infinity, hi = -Infinity;
    for (const v of vals) if (v !== null && Number.isFinite(v)) { lo = Math.min(lo, v); hi = Math.max(hi, v); }
    if (!Number.isFinite(lo)) return [0, 1];
    if (hi - lo < 1e-12) { lo -= 0.5 * Math.abs(lo || 1) * 0.01; hi += 0.5 * Math.abs(hi || 1) * 0.01; }
    const m = 0.05 * (hi - lo); return [lo - m, hi + m];
  }

  function drawTrend() {
    const c = $("trend"), ctx = c.getContext("2d"), w = c.width, h = c.height;
    const pad = { l: 60, r: 60, t: 10, b: 28 };
    axes(ctx, w, h, pad);
    if (trend.length < 2) return;
    const rows = decimated(trend, 1200);
    const t0 = rows[0][0], t1 = rows[rows.length - 1][0];
    const ys = range(rows.flatMap((r) => [r[1], r[2], r[4], r[5]]));
    const us = range(rows.map((r) => r[3]));
    const X = (t) => pad.l + (w - pad.l - pad.r) * (t - t0) / Math.max(t1 - t0, 1e-9);
    const Y = (v) => h - pad.b - (h - pad.t - pad.b) * (v - ys[0]) / (ys[1] - ys[0]);
    const U = (v) => h - pad.b - (h - pad.t - pad.b) * (v - us[0]) / (us[1] - us[0]);
    ctx.fillStyle = "rgba(176,138,0,0.18)";           // the hysteresis band
    for (let i = 1; i < rows.length; i++) {
      const a = rows[i - 1], b = rows[i];
      if (a[4] === null || b[4] === null) continue;
      ctx.beginPath(); ctx.moveTo(X(a[0]), Y(a[5])); ctx.lineTo(X(b[0]), Y(b[5]));
      ctx.lineTo(X(b[0]), Y(b[4])); ctx.lineTo(X(a[0]), Y(a[4])); ctx.closePath(); ctx.fill();
    }
    const line = (col, idx, S) => {
      ctx.strokeStyle = col; ctx.beginPath(); let pen = false;
      for (const r of rows) {
        if (r[idx] === null) { pen = false; continue; }
        if (pen) ctx.lineTo(X(r[0]), S(r[idx])); else ctx.moveTo(X(r[0]), S(r[idx]));
        pen = true;
      }
      ctx.stroke();
    };
    ctx.lineWidth = 1.5;
    line("#2ca02c", 2, Y); line("#d62728", 3, U); line("#1f77b4", 1, Y);
    ctx.fillStyle = "#333";
    ctx.fillText(`${fmt(ys[1])} ${units.pv}`, 2, pad.t + 10); ctx.fillText(`${fmt(ys[0])}`, 2, h - pad.b);
    ctx.fillText(`${fmt(us[1])} ${units.cv}`, w - pad.r + 4, pad.t + 10);
    ctx.fillText(`${fmt(us[0])}`, w - pad.r + 4, h - pad.b);
    ctx.fillText(`t = ${fmt(t0, 6)} s`, pad.l, h - 8);
    ctx.fillText(`${fmt(t1, 6)} s`, w - pad.r - 50, h - 8);
  }

  const COLORS = { fotd: "#1f77b4", sotd: "#ff7f0e", soztd: "#2ca02c", toztd: "#d62728", true: "#555" };
  function drawBode() {
    const c = $("bode"), ctx = c.getContext("2d"), w = c.width, h = c.height;
    const models = info && info.models ? info.models : {};
    const kinds = Object.keys(models).filter((k) => models[k] && models[k].bode);
    $("best").textContent = info && info.best ? `(best: ${info.best})` : "";
    const leg = $("bode-legend"); leg.textContent = "";
    if (!kinds.length) { axes(ctx, w, h, { l: 60, r: 10, t: 10, b: 28 });
      ctx.fillText("no models identified yet", 80, 40); return; }
    const pad = { l: 60, r: 10, t: 10, b: 28 }, half = (h - pad.t - pad.b) / 2;
    axes(ctx, w, h, pad);
    const all = kinds.map((k) => models[k].bode);
    // the band the experiment excited (identification.bode_view), else the data's own span
    const band = all[0].band;
    const lw = all.flatMap((b) => b.w.map(Math.log10));
    const wr = band ? [Math.log10(band.w_lo), Math.log10(band.w_hi)] : [Math.min(...lw), Math.max(...lw)];
    const lm = range(all.flatMap((b) => b.mag.map((m) => 20 * Math.log10(m))));
    const ph = range(all.flatMap((b) => b.phase_deg));
    const X = (wv) => pad.l + (w - pad.l - pad.r) * (Math.log10(wv) - wr[0]) / (wr[1] - wr[0]);
    for (const k of kinds) {
      const b = models[k].bode; ctx.strokeStyle = COLORS[k] || "#000"; ctx.lineWidth = 1.5;
      ctx.beginPath();
      b.w.forEach((wv, i) => { const y = pad.t + half * (1 - (20 * Math.log10(b.mag[i]) - lm[0]) / (lm[1] - lm[0]));
        i ? ctx.lineTo(X(wv), y) : ctx.moveTo(X(wv), y); });
      ctx.stroke(); ctx.beginPath();
      b.w.forEach((wv, i) => { const y = pad.t + half + half * (1 - (b.phase_deg[i] - ph[0]) / (ph[1] - ph[0]));
        i ? ctx.lineTo(X(wv), y) : ctx.moveTo(X(wv), y); });
      ctx.stroke();
      const s = document.createElement("span"); s.style.color = COLORS[k] || "#000";
      const m = models[k];
      s.textContent = `${k}: fit ${fmt(m.fit_percent, 3)} %` + (m.nugap !== undefined && m.nugap !== null ? `, ν-gap ${fmt(m.nugap, 2)}` : "");
      leg.appendChild(s);
    }
    if (band && (band.source === "relay" || band.source === "crossover")) {
      const x = X(band.w_centre);
      ctx.save(); ctx.setLineDash([4, 3]); ctx.strokeStyle = "#555"; ctx.lineWidth = 1;
      ctx.beginPath(); ctx.moveTo(x, pad.t); ctx.lineTo(x, h - pad.b); ctx.stroke(); ctx.restore();
      ctx.fillStyle = "#555";
      ctx.fillText(`${band.source === "relay" ? "relay" : "crossover"} ${fmt(band.w_centre, 3)} rad/s`, x + 4, pad.t + half - 4);
    }
    ctx.fillStyle = "#333";
    ctx.fillText(`|G| dB ${fmt(lm[1], 3)}`, 2, pad.t + 10); ctx.fillText(`${fmt(lm[0], 3)}`, 2, pad.t + half);
    ctx.fillText(`∠G ° ${fmt(ph[1], 3)}`, 2, pad.t + half + 12); ctx.fillText(`${fmt(ph[0], 3)}`, 2, h - pad.b);
    ctx.fillText(`ω = ${fmt(10 ** wr[0], 2)} rad/s`, pad.l, h - 8);
    ctx.fillText(`${fmt(10 ** wr[1], 2)} rad/s`, w - pad.r - 80, h - 8);
  }

  document.querySelectorAll("button[data-cmd]").forEach((b) =>
    b.addEventListener("click", () => command(b.dataset.cmd)));
  $("sp-form").addEventListener("submit", (e) => { e.preventDefault();
    command("SP", parseFloat($("sp-input").value)); });
  $("mode-form").addEventListener("submit", (e) => { e.preventDefault();
    command("mode", $("mode-input").value); });
  loadState().then(connect);
})();
