// The run page: it draws what the server computed (the scene of a tick: links, trails,
// markers and their colours) and decides nothing about the swarm. The camera fit and
// the drawing order follow supervisor/src/view/draw.rs, so a video frame and this page
// show the same picture of a tick.
'use strict';
const PAD = 0.6, TITLE_PX = 28, TRAIL = 20, BASE_RATE = 20, MARKER = 0.22, MIN_MARKER_PX = 14;
const id = decodeURIComponent(location.pathname.split('/').pop());
const q = new URLSearchParams(location.search);
const arena = document.getElementById('arena'), ctx = arena.getContext('2d');
const chart = document.getElementById('chart'), cctx = chart.getContext('2d');
const timeline = document.getElementById('timeline'), tctx = timeline.getContext('2d');
const el = (x) => document.getElementById(x);
const view = {
  ready: false, tick: null, camera: null, subswarms: null, robots: 0, scenesShown: 0,
  live: false, lastTick: 0, scene: null,
};
window.swarmView = view;
let meta = null, metrics = null, userCamera = null, selected = null, playing = false;
let wanted = null, inFlight = false, source = null;

const hex = (c) => '#' + c.map((v) => v.toString(16).padStart(2, '0')).join('');
const faded = (c) => c.map((v) => Math.floor((v + 2 * 255) / 3));

function fit(bounds, w, h) {
  const [x0, y0, x1, y1] = bounds;
  const bw = (x1 - x0) + 2 * PAD, bh = (y1 - y0) + 2 * PAD;
  const hh = h - TITLE_PX;
  const scale = Math.min(w / Math.max(bw, 1e-9), hh / Math.max(bh, 1e-9));
  const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2;
  return { scale, ox: w / 2 - scale * cx, oy: hh / 2 + scale * cy + TITLE_PX };
}

function cameraFor(scene) {
  if (el('follow').checked) {
    const live = scene.robots.filter((r) => r.alive);
    const base = userCamera || fit(scene.bounds, arena.width, arena.height);
    if (live.length) {
      const cx = live.reduce((s, r) => s + r.x, 0) / live.length;
      const cy = live.reduce((s, r) => s + r.y, 0) / live.length;
      return { scale: base.scale, ox: arena.width / 2 - base.scale * cx,
               oy: (arena.height - TITLE_PX) / 2 + base.scale * cy + TITLE_PX };
    }
    return base;
  }
  return userCamera || fit(scene.bounds, arena.width, arena.height);
}

function draw(scene) {
  const cam = cameraFor(scene);
  const px = (x, y) => [Math.round(cam.ox + cam.scale * x), Math.round(cam.oy - cam.scale * y)];
  ctx.fillStyle = '#fff';
  ctx.fillRect(0, 0, arena.width, arena.height);
  if (el('trails').checked) {
    ctx.lineWidth = 2;
    scene.trails.forEach((t, i) => {
      if (t.length < 2) return;
      ctx.strokeStyle = hex(faded(scene.robots[i] ? scene.robots[i].colour : [200, 208, 216]));
      ctx.beginPath();
      t.forEach((p, k) => { const [a, b] = px(p[0], p[1]); k ? ctx.lineTo(a, b) : ctx.moveTo(a, b); });
      ctx.stroke();
    });
  }
  if (el('links').checked) {
    ctx.lineWidth = 1;
    ctx.strokeStyle = '#c8d0d8';
    ctx.beginPath();
    for (const [i, j] of scene.links) {
      const p = scene.robots[i], r = scene.robots[j];
      const [a, b] = px(p.x, p.y), [c, d] = px(r.x, r.y);
      ctx.moveTo(a, b); ctx.lineTo(c, d);
    }
    ctx.stroke();
  }
  const zoom = Math.max(1, MIN_MARKER_PX / (MARKER * cam.scale));
  for (const m of scene.robots) {
    ctx.beginPath();
    m.corners.forEach((c, k) => {
      const [a, b] = px(m.x + zoom * (c[0] - m.x), m.y + zoom * (c[1] - m.y));
      k ? ctx.lineTo(a, b) : ctx.moveTo(a, b);
    });
    ctx.closePath();
    ctx.fillStyle = hex(m.colour);
    ctx.fill();
    ctx.lineWidth = 1;
    ctx.strokeStyle = '#282828';
    ctx.stroke();
  }
  if (selected !== null && scene.robots[selected]) {
    const m = scene.robots[selected];
    const [a, b] = px(m.x, m.y);
    ctx.strokeStyle = hex(m.colour);
    ctx.setLineDash([6, 4]);
    ctx.beginPath();
    ctx.arc(a, b, scene.radius * cam.scale, 0, 2 * Math.PI);
    ctx.stroke();
    ctx.setLineDash([]);
    el('info').textContent = `robot ${m.id}: ${m.alive ? m.state : 'dead'}, sub-swarm ${m.group ?? '–'}, ` +
      `heading ${(m.heading * 180 / Math.PI).toFixed(1)}°, at (${m.x.toFixed(2)}, ${m.y.toFixed(2)}); circle: radius r = ${scene.radius}`;
  }
  const s = meta.scenario;
  ctx.fillStyle = '#000';
  ctx.font = '16px "DejaVu Sans", sans-serif';
  ctx.textBaseline = 'top';
  ctx.fillText(`${s.algorithm} · ${s.robots} robots · α = ${s.alpha} · seed ${s.seed} · tick ${scene.tick} · ` +
    `${scene.subswarms} sub-swarm${scene.subswarms === 1 ? '' : 's'}`, 8, 6);
  Object.assign(view, { tick: scene.tick, camera: cam, subswarms: scene.subswarms,
                        robots: scene.robots.length, scene, ready: true });
  view.scenesShown += 1;
  el('tick').textContent = `tick ${scene.tick} / ${view.lastTick}`;
  el('slider').value = scene.tick;
  drawChart();
}

// Only the newest wanted tick is fetched; ticks wanted meanwhile are skipped.
function show(t) {
  wanted = Math.max(0, Math.min(t, view.lastTick));
  if (inFlight) return;
  inFlight = true;
  const t0 = wanted;
  const trail = el('trails').checked ? TRAIL : 0;
  fetch(`/api/runs/${encodeURIComponent(id)}/scene?tick=${t0}&trail=${trail}`)
    .then((r) => r.ok ? r.json() : r.json().then((e) => Promise.reject(e.error)))
    .then((scene) => { view.scene = scene; draw(scene); })
    .catch((e) => { el('info').textContent = String(e); })
    .finally(() => { inFlight = false; if (wanted !== t0) show(wanted); });
}

// Faults that last (the server pairs each start with its end) and their colours.
const FAULT_COLOURS = { pause: '#9467bd', mute: '#ff7f0e', deaf: '#17becf', partition: '#8c564b',
                        'sensor-bias': '#bcbd22', 'sensor-freeze': '#5254a3' };
const faultColour = (kind) => FAULT_COLOURS[kind] || '#e377c2';
const DROPS = '#a0a0a0', LANE = 12, LANE_GAP = 3, PLOT_L = 50, PLOT_R = 60;

// Radio messages lost each tick (frames and broadcasts), from metrics.csv.
function dropsOf(rows, col) {
  const cs = ['dropped_frames', 'dropped_broadcasts'].map(col).filter((c) => c >= 0);
  return rows.map((r) => cs.reduce((s, c) => s + (r[c] || 0), 0));
}

// The timeline under the controls: one lane per kind of lasting fault, one of the other
// events, one of the radio drops, on the chart's time axis; a click goes to that tick.
function drawTimeline(tMax, ticks, drops) {
  const faults = meta.faults || [];
  const kinds = [...new Set(faults.map((f) => f.kind))];
  const names = [...kinds, 'events', 'drops'];
  const W = timeline.width, H = names.length * (LANE + LANE_GAP) + LANE_GAP;
  if (timeline.height !== H) timeline.height = H;
  const x = (t) => PLOT_L + (W - PLOT_L - PLOT_R) * t / tMax;
  const lanes = names.map((name, k) => ({ name, y: LANE_GAP + k * (LANE + LANE_GAP), h: LANE }));
  tctx.fillStyle = '#fff'; tctx.fillRect(0, 0, W, H);
  tctx.font = '10px "DejaVu Sans", sans-serif'; tctx.textBaseline = 'middle';
  for (const l of lanes) {
    tctx.fillStyle = '#f4f4f4'; tctx.fillRect(PLOT_L, l.y, W - PLOT_L - PLOT_R, l.h);
    tctx.fillStyle = '#555'; tctx.fillText(l.name, 4, l.y + l.h / 2);
  }
  for (const f of faults) {
    const l = lanes[kinds.indexOf(f.kind)];
    const a = x(f.from), b = x(f.to ?? tMax);
    tctx.fillStyle = faultColour(f.kind); tctx.fillRect(a, l.y, Math.max(b - a, 2), l.h);
  }
  const ev = lanes[kinds.length];
  for (const e of meta.events || []) {
    if (e.kind === 'fault-end' || e.kind === 'resume' || kinds.includes(e.kind)) continue;
    tctx.fillStyle = e.kind === 'kill' || e.kind === 'death' ? '#d62728' : e.kind === 'respawn' ? '#2ca02c' : '#555';
    tctx.fillRect(x(e.tick) - 1, ev.y, 3, ev.h);
  }
  const dl = lanes[kinds.length + 1];
  const dMax = drops.reduce((m, d) => Math.max(m, d), 0);
  const w = Math.max(1, (W - PLOT_L - PLOT_R) / tMax);
  tctx.fillStyle = DROPS;
  drops.forEach((d, k) => {
    if (d > 0) { const h = Math.max(1, dl.h * d / dMax); tctx.fillRect(x(ticks[k]), dl.y + dl.h - h, w, h); }
  });
  if (view.tick !== null) { tctx.fillStyle = '#000'; tctx.fillRect(Math.round(x(view.tick)), 0, 1, H); }
  view.timeline = { left: PLOT_L, right: PLOT_R, width: W, tMax, lanes, dropsMax: dMax };
}

timeline.addEventListener('click', (e) => {
  if (!view.timeline) return;
  const { left, right, width, tMax } = view.timeline;
  el('status').dataset.following = 'no';
  show(Math.round((e.offsetX - left) / (width - left - right) * tMax));
});

function drawChart() {
  const W = chart.width, H = chart.height, L = PLOT_L, R = PLOT_R, T = 12, B = 28;
  cctx.fillStyle = '#fff'; cctx.fillRect(0, 0, W, H);
  if (!metrics || !metrics.rows.length) return;
  const col = (n) => metrics.columns.indexOf(n);
  const ticks = metrics.rows.map((r) => r[col('tick')]);
  const tMax = Math.max(meta.scenario.steps, ticks[ticks.length - 1], 1);
  // Drops change only when rows come, not with every tick drawn.
  if (!metrics.drops || metrics.drops.length !== metrics.rows.length) metrics.drops = dropsOf(metrics.rows, col);
  const drops = metrics.drops;
  drawTimeline(tMax, ticks, drops);
  const nMax = Math.max(meta.scenario.robots, 1);
  const dMax = metrics.rows.reduce((m, r) => Math.max(m, r[col('distance')]), 1e-9);
  const x = (t) => L + (W - L - R) * t / tMax;
  const yN = (v) => H - B - (H - T - B) * v / nMax;
  const yD = (v) => H - B - (H - T - B) * v / dMax;
  cctx.strokeStyle = '#ddd'; cctx.lineWidth = 1;
  cctx.strokeRect(L, T, W - L - R, H - T - B);
  // Lasting faults as bands behind the series, drops as bars in the lowest quarter.
  cctx.globalAlpha = 0.18;
  for (const f of meta.faults || []) {
    const a = x(f.from), b = x(f.to ?? tMax);
    cctx.fillStyle = faultColour(f.kind); cctx.fillRect(a, T, Math.max(b - a, 2), H - T - B);
  }
  cctx.globalAlpha = 1;
  const dropMax = drops.reduce((m, d) => Math.max(m, d), 0);
  cctx.fillStyle = DROPS;
  drops.forEach((d, k) => {
    if (d > 0) { const h = (H - T - B) / 4 * d / dropMax; cctx.fillRect(x(ticks[k]), H - B - h, Math.max(1, (W - L - R) / tMax), h); }
  });
  cctx.fillStyle = '#555'; cctx.font = '12px "DejaVu Sans", sans-serif'; cctx.textBaseline = 'middle';
  cctx.fillText(String(nMax), 8, yN(nMax)); cctx.fillText('0', 8, yN(0));
  cctx.fillText(dMax.toFixed(2), W - R + 6, yD(dMax)); cctx.fillText('time (ticks)', L, H - 10);
  cctx.fillText(String(tMax), W - R - 30, H - 10);
  const series = [['alive', '#7f7f7f', yN], ['connected', '#1f77b4', yN], ['subswarms', '#d62728', yN], ['distance', '#2ca02c', yD]];
  for (const [name, colour, y] of series) {
    const c = col(name);
    cctx.strokeStyle = colour; cctx.lineWidth = 2; cctx.beginPath();
    metrics.rows.forEach((r, k) => { const a = x(r[col('tick')]), b = y(r[c]); k ? cctx.lineTo(a, b) : cctx.moveTo(a, b); });
    cctx.stroke();
  }
  for (const e of meta.events || []) {
    cctx.fillStyle = e.kind === 'kill' || e.kind === 'death' ? '#d62728' : e.kind === 'respawn' ? '#2ca02c' : '#9467bd';
    cctx.fillRect(x(e.tick) - 1, H - B - 8, 3, 8);
  }
  if (view.tick !== null) {
    cctx.strokeStyle = '#000'; cctx.lineWidth = 1; cctx.beginPath();
    cctx.moveTo(x(view.tick) + 0.5, T); cctx.lineTo(x(view.tick) + 0.5, H - B); cctx.stroke();
  }
  const kinds = [...new Set((meta.faults || []).map((f) => f.kind))];
  el('legend').innerHTML = series.map(([n, c]) => `<span style="color:${c}">■</span> ${n}`).join(' &nbsp; ') +
    ' (distance on the right axis) &nbsp; <span style="color:#d62728">▮</span> kill/death <span style="color:#2ca02c">▮</span> respawn <span style="color:#9467bd">▮</span> other event' +
    kinds.map((k) => ` &nbsp; <span style="color:${faultColour(k)}">█</span> ${k}`).join('') +
    (dropMax > 0 ? ` &nbsp; <span style="color:${DROPS}">▮</span> radio drops (at most ${dropMax} a tick)` : '');
  view.chartDrawn = (view.chartDrawn || 0) + 1;
}

// metrics.csv comes a page at a time (at most 5,000 rows each); the next page starts at
// the cursor the last one gave, so a live run only asks for its new rows.
let metricsNext = null;
function loadMetrics() {
  const page = () => fetch(`/api/runs/${encodeURIComponent(id)}/metrics` +
      (metricsNext === null ? '' : `?cursor=${metricsNext}`))
    .then((r) => r.ok ? r.json() : null)
    .then((m) => {
      if (!m || !m.columns.length) return;
      if (metricsNext === null || !metrics) metrics = { columns: m.columns, rows: [] };
      for (const row of m.rows) metrics.rows.push(row);
      metricsNext = m.next;
      if (m.more) return page();
    });
  return page();
}

// The run's JSON (its events and fault spans grow while it goes), then its new metrics.
function refresh() {
  return fetch(`/api/runs/${encodeURIComponent(id)}`).then((r) => r.ok ? r.json() : meta)
    .then((m) => { meta = m; return loadMetrics(); }).then(drawChart);
}

function goLive() {
  source = new EventSource(`/api/runs/${encodeURIComponent(id)}/live?trail=${TRAIL}`);
  source.addEventListener('scene', (ev) => {
    const scene = JSON.parse(ev.data);
    view.lastTick = Math.max(view.lastTick, scene.tick);
    el('slider').max = view.lastTick;
    if (el('status').dataset.following !== 'no') { view.scene = scene; draw(scene); }
  });
  source.addEventListener('end', () => {
    source.close(); view.live = false;
    el('status').textContent = 'finished'; el('status').className = '';
    refresh();
  });
  setInterval(() => { if (view.live) refresh(); }, 1000);
}

fetch(`/api/runs/${encodeURIComponent(id)}`)
  .then((r) => r.ok ? r.json() : r.json().then((e) => Promise.reject(e.error)))
  .then((m) => {
    meta = m;
    el('title').textContent = id;
    view.lastTick = m.last_tick ?? 0;
    view.live = m.live;
    el('slider').max = view.lastTick;
    el('status').textContent = m.live ? 'live' : m.status;
    el('status').className = m.live ? 'live' : '';
    return loadMetrics();
  })
  .then(() => {
    if (view.live && !q.has('tick')) { goLive(); } else { show(Number(q.get('tick') ?? 0)); }
  })
  .catch((e) => { el('title').textContent = id; el('info').textContent = String(e); });

el('slider').addEventListener('input', () => { el('status').dataset.following = 'no'; show(Number(el('slider').value)); });
el('step').addEventListener('click', () => { el('status').dataset.following = 'no'; show((view.tick ?? 0) + 1); });
el('step-back').addEventListener('click', () => { el('status').dataset.following = 'no'; show((view.tick ?? 0) - 1); });
el('play').addEventListener('click', () => { playing = !playing; el('play').textContent = playing ? '❚❚' : '▶'; el('status').dataset.following = 'no'; });
for (const box of ['links', 'trails', 'follow']) el(box).addEventListener('change', () => view.scene && (box === 'trails' ? show(view.tick) : draw(view.scene)));
el('fit').addEventListener('click', () => { userCamera = null; el('follow').checked = false; view.scene && draw(view.scene); });
document.addEventListener('keydown', (e) => {
  if (e.key === ' ') { el('play').click(); e.preventDefault(); }
  if (e.key === 'ArrowRight') el('step').click();
  if (e.key === 'ArrowLeft') el('step-back').click();
});
let last = performance.now(), carry = 0;
(function loop(now) {
  if (playing && view.tick !== null && view.tick < view.lastTick) {
    carry += (now - last) / 1000 * BASE_RATE * Number(el('speed').value);
    if (carry >= 1) { const n = Math.floor(carry); carry -= n; show(Math.min(view.tick + n, view.lastTick)); }
  } else { carry = 0; }
  last = now;
  requestAnimationFrame(loop);
})(last);
let drag = null;
arena.addEventListener('mousedown', (e) => { drag = { x: e.offsetX, y: e.offsetY, moved: false }; });
arena.addEventListener('mousemove', (e) => {
  if (!drag || !view.camera) return;
  const dx = e.offsetX - drag.x, dy = e.offsetY - drag.y;
  if (Math.abs(dx) + Math.abs(dy) > 2) drag.moved = true;
  if (!drag.moved) return;
  userCamera = { ...view.camera, ox: view.camera.ox + dx, oy: view.camera.oy + dy };
  drag.x = e.offsetX; drag.y = e.offsetY;
  draw(view.scene);
});
arena.addEventListener('mouseup', (e) => {
  if (drag && !drag.moved && view.scene && view.camera) {
    const c = view.camera;
    const wx = (e.offsetX - c.ox) / c.scale, wy = (c.oy - e.offsetY) / c.scale;
    let best = null, bd = Infinity;
    for (const m of view.scene.robots) { const d = Math.hypot(m.x - wx, m.y - wy); if (d < bd) { bd = d; best = m.id; } }
    selected = bd < 0.5 ? best : null;
    if (selected === null) el('info').textContent = '';
    draw(view.scene);
  }
  drag = null;
});
arena.addEventListener('wheel', (e) => {
  if (!view.camera) return;
  e.preventDefault();
  const c = view.camera, k = Math.exp(-e.deltaY * 0.001);
  userCamera = { scale: c.scale * k, ox: e.offsetX - (e.offsetX - c.ox) * k, oy: e.offsetY - (e.offsetY - c.oy) * k };
  draw(view.scene);
}, { passive: false });
