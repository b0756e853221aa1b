'use strict';
// The lasesom latent-space explorer: reads the JSON embedded in the page and
// draws everything into SVG. No library, no network.
(function () {
  const D = JSON.parse(document.getElementById('explore-data').textContent);
  const NS = 'http://www.w3.org/2000/svg';
  const TAB = ['#1f77b4', '#ff7f0e', '#2ca02c', '#d62728', '#9467bd', '#8c564b', '#e377c2',
    '#7f7f7f', '#bcbd22', '#17becf', '#aec7e8', '#ffbb78', '#98df8a', '#ff9896', '#c5b0d5',
    '#c49c94', '#f7b6d2', '#c7c7c7', '#dbdb8d', '#9edae5'];
  const METHOD = { 'geodesic': '#000000', 'geodesic-from-graph': '#0046dc', 'linear': '#f08c00',
    'shortest-path': '#8200aa' };
  const EXTRA = ['#009670', '#6e6e6e', '#b8860b'];
  const TRACE = '#aa0014';
  const classColour = (c) => TAB[c % TAB.length];
  const methodColour = (m, i) => METHOD[m] || EXTRA[i % EXTRA.length];
  const state = { hovered: null, pickA: null, pickB: null, plan: null, frame: 0, playing: false, dim: 0, step: 0 };

  // ---- small DOM helpers ------------------------------------------------
  function svgEl(tag, attrs, parent) {
    const e = document.createElementNS(NS, tag);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (parent) parent.appendChild(e);
    return e;
  }
  function htmlEl(tag, attrs, text, parent) {
    const e = document.createElement(tag);
    for (const k in attrs) e.setAttribute(k, attrs[k]);
    if (text !== undefined && text !== null) e.textContent = text;
    if (parent) parent.appendChild(e);
    return e;
  }
  function clear(e) { while (e.firstChild) e.removeChild(e.firstChild); }
  function fmt(v) {
    if (!isFinite(v)) return String(v);
    const a = Math.abs(v);
    if (a !== 0 && (a < 1e-3 || a >= 1e5)) return v.toExponential(2);
    return Number(v.toPrecision(4)).toString();
  }
  const className = (c) => (D.class_names[c] !== undefined ? D.class_names[c] : String(c));

  // ---- shapes: the oblique view of the figures (azimuth -60°, elevation 30°) --
  const AZ = -60 * Math.PI / 180, EL = 30 * Math.PI / 180;
  const RIGHT = [-Math.sin(AZ), Math.cos(AZ), 0];
  const UP = [-Math.sin(EL) * Math.cos(AZ), -Math.sin(EL) * Math.sin(AZ), Math.cos(EL)];
  const TOWARD = [Math.cos(EL) * Math.cos(AZ), Math.cos(EL) * Math.sin(AZ), Math.sin(EL)];
  const dot = (a, p) => a[0] * p[0] + a[1] * p[1] + a[2] * p[2];
  function centroid(s) {
    const c = [0, 0, 0];
    for (const p of s) { c[0] += p[0] / s.length; c[1] += p[1] / s.length; c[2] += p[2] / s.length; }
    return c;
  }
  function projected(s, c) {
    return s.map((p) => {
      const q = [p[0] - c[0], p[1] - c[1], p[2] - c[2]];
      return { u: dot(RIGHT, q), v: dot(UP, q), d: dot(TOWARD, q), z: p[2] };
    });
  }
  // A common scale for a set of shapes; `centre(s)` gives the point subtracted.
  function makeView(shapes, centre) {
    const b = { u0: Infinity, u1: -Infinity, v0: Infinity, v1: -Infinity, z0: Infinity, z1: -Infinity };
    const step = Math.max(1, Math.floor(shapes.length / 400));
    for (let i = 0; i < shapes.length; i += step) {
      for (const p of projected(shapes[i], centre(shapes[i]))) {
        b.u0 = Math.min(b.u0, p.u); b.u1 = Math.max(b.u1, p.u);
        b.v0 = Math.min(b.v0, p.v); b.v1 = Math.max(b.v1, p.v);
        b.z0 = Math.min(b.z0, p.z); b.z1 = Math.max(b.z1, p.z);
      }
    }
    const span = Math.max(b.u1 - b.u0, b.v1 - b.v0, 1e-12);
    for (const [lo, hi] of [['u0', 'u1'], ['v0', 'v1']]) {
      if (b[hi] - b[lo] < 0.05 * span) { const m = (b[lo] + b[hi]) / 2; b[lo] = m - 0.025 * span; b[hi] = m + 0.025 * span; }
    }
    // leave a little room for shapes the sampled bounds missed
    const pu = 0.06 * (b.u1 - b.u0), pv = 0.06 * (b.v1 - b.v0);
    b.u0 -= pu; b.u1 += pu; b.v0 -= pv; b.v1 += pv;
    b.centre = centre;
    return b;
  }
  const VIRIDIS = [[68, 1, 84], [71, 44, 122], [59, 81, 139], [44, 113, 142], [33, 144, 141],
    [39, 173, 129], [92, 200, 99], [170, 220, 50], [253, 231, 37]];
  function viridis(t) {
    t = Math.min(1, Math.max(0, isFinite(t) ? t : 0));
    const x = t * (VIRIDIS.length - 1), i = Math.min(VIRIDIS.length - 2, Math.floor(x)), f = x - i;
    const c = VIRIDIS[i].map((a, k) => Math.round(a + (VIRIDIS[i + 1][k] - a) * f));
    return 'rgb(' + c.join(',') + ')';
  }
  // Draws shape `s` into group `g` of a w × h box.
  function drawShape(g, s, view, w, h, colour, opts) {
    opts = opts || {};
    const pad = 6;
    const sc = Math.min((w - 2 * pad) / (view.u1 - view.u0), (h - 2 * pad) / (view.v1 - view.v0));
    const uc = (view.u0 + view.u1) / 2, vc = (view.v0 + view.v1) / 2;
    const pts = projected(s, view.centre(s));
    const px = (p) => [w / 2 + sc * (p.u - uc), h / 2 - sc * (p.v - vc)];
    const opacity = opts.opacity === undefined ? 1 : opts.opacity;
    if (D.shape_kind === 'markers') {
      const xy = pts.map(px);
      svgEl('polyline', { points: xy.map((q) => q[0].toFixed(1) + ',' + q[1].toFixed(1)).join(' '),
        fill: 'none', stroke: colour, 'stroke-width': opts.width || 2.5, 'stroke-linejoin': 'round',
        'stroke-linecap': 'round', opacity: opacity, class: 'shape-el' }, g);
      xy.forEach((q, i) => svgEl('circle', { cx: q[0].toFixed(1), cy: q[1].toFixed(1), r: i === 0 ? 4 : 2.3,
        fill: colour, opacity: opacity, class: 'shape-el' }, g));
    } else {
      const order = pts.map((_, i) => i).sort((a, b) => pts[a].d - pts[b].d);
      const zs = view.z1 - view.z0;
      for (const i of order) {
        const q = px(pts[i]);
        const c = colour || viridis(0.05 + 0.9 * (zs > 1e-12 ? (pts[i].z - view.z0) / zs : 0.5));
        svgEl('circle', { cx: q[0].toFixed(1), cy: q[1].toFixed(1), r: opts.r || 1.6, fill: c,
          opacity: opacity, class: 'shape-el' }, g);
      }
    }
  }
  function shapeBox(parent, w, h) {
    return svgEl('svg', { width: w, height: h, viewBox: '0 0 ' + w + ' ' + h }, parent);
  }

  // ---- page skeleton ----------------------------------------------------
  const app = document.getElementById('app');
  const header = htmlEl('header', {}, null, app);
  htmlEl('h1', {}, D.title, header);
  for (const n of D.notes) htmlEl('p', {}, n, header);
  const main = htmlEl('main', {}, null, app);
  const left = htmlEl('div', { class: 'col' }, null, main);
  const right = htmlEl('div', { class: 'col' }, null, main);

  // ---- the latent map -----------------------------------------------------
  const MW = 640, MH = 580, ML = 62, MR = 14, MT = 14, MB = 50;
  const mapSec = htmlEl('section', { id: 'map-section' }, null, left);
  htmlEl('h2', {}, 'Latent map', mapSec);
  htmlEl('p', { class: 'hint' }, 'Hover a point: its decoded shape. Click two points: the planned paths between them (nearest precomputed pair).', mapSec);
  const map = svgEl('svg', { id: 'map', width: MW, height: MH, viewBox: '0 0 ' + MW + ' ' + MH }, mapSec);
  const ext = { x0: Infinity, x1: -Infinity, y0: Infinity, y1: -Infinity };
  const seeXY = (p) => { ext.x0 = Math.min(ext.x0, p[0]); ext.x1 = Math.max(ext.x1, p[0]); ext.y0 = Math.min(ext.y0, p[1]); ext.y1 = Math.max(ext.y1, p[1]); };
  D.points.forEach((p) => seeXY(p.xy));
  D.plans.forEach((pl) => pl.paths.forEach((pa) => pa.xy.forEach(seeXY)));
  if (D.trace) D.trace.xy.forEach(seeXY);
  for (const [lo, hi] of [['x0', 'x1'], ['y0', 'y1']]) {
    const s = ext[hi] - ext[lo] || Math.abs(ext[hi]) || 1;
    ext[lo] -= 0.04 * s; ext[hi] += 0.04 * s;
  }
  const X = (x) => ML + (x - ext.x0) / (ext.x1 - ext.x0) * (MW - ML - MR);
  const Y = (y) => MH - MB - (y - ext.y0) / (ext.y1 - ext.y0) * (MH - MT - MB);
  function drawAxes() {
    svgEl('rect', { x: ML, y: MT, width: MW - ML - MR, height: MH - MT - MB, fill: '#fff', stroke: '#999' }, map);
    const ticks = (lo, hi) => {
      const raw = (hi - lo) / 6, mag = Math.pow(10, Math.floor(Math.log10(raw)));
      const step = [1, 2, 5, 10].map((m) => m * mag).find((s) => s >= raw);
      const out = [];
      for (let t = Math.ceil(lo / step) * step; t <= hi; t += step) out.push(Math.abs(t) < step * 1e-9 ? 0 : t);
      return out;
    };
    for (const t of ticks(ext.x0, ext.x1)) {
      svgEl('line', { x1: X(t), x2: X(t), y1: MT, y2: MH - MB, stroke: '#eee' }, map);
      svgEl('text', { x: X(t), y: MH - MB + 16, 'font-size': 11, 'text-anchor': 'middle', fill: '#444' }, map).textContent = fmt(t);
    }
    for (const t of ticks(ext.y0, ext.y1)) {
      svgEl('line', { x1: ML, x2: MW - MR, y1: Y(t), y2: Y(t), stroke: '#eee' }, map);
      svgEl('text', { x: ML - 5, y: Y(t) + 4, 'font-size': 11, 'text-anchor': 'end', fill: '#444' }, map).textContent = fmt(t);
    }
    svgEl('text', { x: (ML + MW - MR) / 2, y: MH - 10, 'font-size': 13, 'text-anchor': 'middle' }, map).textContent = D.axes[0];
    const yl = svgEl('text', { x: 14, y: (MT + MH - MB) / 2, 'font-size': 13, 'text-anchor': 'middle',
      transform: 'rotate(-90 14 ' + (MT + MH - MB) / 2 + ')' }, map);
    yl.textContent = D.axes[1];
  }
  drawAxes();
  const pointLayer = svgEl('g', { id: 'points' }, map);
  const r = D.points.length > 3000 ? 2 : 3;
  const pix = D.points.map((p) => [X(p.xy[0]), Y(p.xy[1])]);
  D.points.forEach((p, i) => svgEl('circle', { cx: pix[i][0].toFixed(1), cy: pix[i][1].toFixed(1), r: r,
    fill: classColour(p.label), 'fill-opacity': 0.6, class: 'pt' }, pointLayer));
  const traceLayer = svgEl('g', { id: 'trace-layer' }, map);
  const planLayer = svgEl('g', { id: 'plan-layer' }, map);
  const markLayer = svgEl('g', { id: 'marks' }, map);
  const hoverRing = svgEl('circle', { r: 7, fill: 'none', stroke: '#000', 'stroke-width': 2, visibility: 'hidden' }, markLayer);
  const legend = htmlEl('div', { class: 'legend' }, null, mapSec);
  const present = new Set(D.points.map((p) => p.label));
  D.class_names.forEach((n, c) => {
    if (!present.has(c)) return;
    const s = htmlEl('span', {}, null, legend);
    htmlEl('i', { style: 'background:' + classColour(c) }, null, s);
    s.appendChild(document.createTextNode(n));
  });

  function mapXY(ev) {
    const b = map.getBoundingClientRect();
    return [(ev.clientX - b.left) * MW / b.width, (ev.clientY - b.top) * MH / b.height];
  }
  function nearest(xy, maxDist) {
    let best = -1, bd = maxDist * maxDist;
    for (let i = 0; i < pix.length; i++) {
      const dx = pix[i][0] - xy[0], dy = pix[i][1] - xy[1], d = dx * dx + dy * dy;
      if (d <= bd) { bd = d; best = i; }
    }
    return best;
  }

  // ---- hovered shape ------------------------------------------------------
  const shapeSec = htmlEl('section', { id: 'shape-section' }, null, right);
  htmlEl('h2', {}, 'Decoded shape', shapeSec);
  const hoverInfo = htmlEl('p', { class: 'info', id: 'hover-info' }, 'Hover a point of the map.', shapeSec);
  const shapeSvg = shapeBox(shapeSec, 320, 240);
  shapeSvg.setAttribute('id', 'shape-view');
  const pointView = makeView(D.points.map((p) => p.shape), centroid);
  function showPoint(i) {
    state.hovered = i;
    const p = D.points[i];
    hoverRing.setAttribute('cx', pix[i][0]); hoverRing.setAttribute('cy', pix[i][1]);
    hoverRing.setAttribute('visibility', 'visible');
    hoverInfo.textContent = 'sample ' + p.index + ' · class ' + className(p.label) +
      ' · map (' + fmt(p.xy[0]) + ', ' + fmt(p.xy[1]) + ')';
    clear(shapeSvg);
    drawShape(shapeSvg, p.shape, pointView, 320, 240, D.shape_kind === 'markers' ? classColour(p.label) : null, { r: 2 });
  }
  map.addEventListener('mousemove', (ev) => {
    const i = nearest(mapXY(ev), 14);
    if (i >= 0 && i !== state.hovered) showPoint(i);
  });

  // ---- plans --------------------------------------------------------------
  const planSec = htmlEl('section', { id: 'plan-section' }, null, right);
  htmlEl('h2', {}, 'Planned paths', planSec);
  const planInfo = htmlEl('p', { class: 'info', id: 'plan-info' },
    D.plans.length ? 'Click two points of the map (' + D.plans.length + ' pairs were planned).' : 'No plans in this report.', planSec);
  const planBody = htmlEl('div', { id: 'plan-body' }, null, planSec);
  const planView = makeView([].concat(...D.plans.map((pl) => [].concat(...pl.paths.map((pa) => pa.shapes)))).concat([D.points[0].shape]),
    () => [0, 0, 0]);
  function pickMark(i, name) {
    const g = svgEl('g', { class: 'pick' }, markLayer);
    svgEl('circle', { cx: pix[i][0], cy: pix[i][1], r: 6, fill: '#fff', stroke: '#000', 'stroke-width': 2 }, g);
    svgEl('text', { x: pix[i][0] + 8, y: pix[i][1] - 6, 'font-size': 14, 'font-weight': 'bold' }, g).textContent = name;
  }
  function clearPicks() { markLayer.querySelectorAll('.pick').forEach((e) => e.remove()); }
  function bestPlan(a, b) {
    const pa = D.points[a].xy, pb = D.points[b].xy;
    const d2 = (p, q) => (p[0] - q[0]) ** 2 + (p[1] - q[1]) ** 2;
    let best = null;
    D.plans.forEach((pl, k) => {
      const f = D.points[pl.from].xy, t = D.points[pl.to].xy;
      const fwd = d2(pa, f) + d2(pb, t), rev = d2(pa, t) + d2(pb, f);
      const c = Math.min(fwd, rev);
      if (!best || c < best.cost) best = { k: k, cost: c, reversed: rev < fwd };
    });
    return best;
  }
  function showPlan(a, b) {
    clear(planLayer); clear(planBody);
    const best = bestPlan(a, b);
    if (!best) { planInfo.textContent = 'No plans in this report.'; return; }
    const pl = D.plans[best.k];
    state.plan = best.k;
    const from = best.reversed ? pl.to : pl.from, to = best.reversed ? pl.from : pl.to;
    const exact = from === a && to === b;
    planInfo.textContent = (exact ? 'Planned pair: ' : 'Nearest precomputed pair: ') + 'sample ' + D.points[from].index +
      ' (' + className(D.points[from].label) + ') → sample ' + D.points[to].index + ' (' + className(D.points[to].label) + ')' +
      (exact ? '' : '; you picked samples ' + D.points[a].index + ' → ' + D.points[b].index);
    const table = htmlEl('table', { id: 'plan-table' }, null, planBody);
    const hr = htmlEl('tr', {}, null, table);
    ['', 'method', 'length on the manifold', 'vs linear'].forEach((t) => htmlEl('th', {}, t, hr));
    const lin = pl.paths.find((p) => p.method === 'linear');
    pl.paths.forEach((pa, i) => {
      const col = methodColour(pa.method, i);
      const xy = best.reversed ? pa.xy.slice().reverse() : pa.xy;
      const pts = xy.map((q) => X(q[0]).toFixed(1) + ',' + Y(q[1]).toFixed(1)).join(' ');
      svgEl('polyline', { points: pts, fill: 'none', stroke: '#fff', 'stroke-width': 6, 'stroke-linejoin': 'round', 'stroke-linecap': 'round' }, planLayer);
      svgEl('polyline', { points: pts, fill: 'none', stroke: col, 'stroke-width': 2.5, 'stroke-linejoin': 'round', 'stroke-linecap': 'round', class: 'plan-path' }, planLayer);
      const tr = htmlEl('tr', {}, null, table);
      const sw = htmlEl('td', {}, null, tr);
      htmlEl('span', { style: 'display:inline-block;width:18px;height:4px;background:' + col }, null, sw);
      htmlEl('td', {}, pa.method, tr);
      htmlEl('td', { class: 'num' }, fmt(pa.length), tr);
      htmlEl('td', { class: 'num' }, lin && lin.length > 0 ? (pa.length / lin.length).toFixed(3) : '', tr);
    });
    pl.paths.forEach((pa, i) => {
      htmlEl('div', { class: 'hint' }, pa.method + ' (length ' + fmt(pa.length) + ')', planBody);
      const strip = htmlEl('div', { class: 'strip' }, null, planBody);
      const shapes = best.reversed ? pa.shapes.slice().reverse() : pa.shapes;
      shapes.forEach((s) => drawShape(shapeBox(strip, 76, 64), s, planView, 76, 64, methodColour(pa.method, i), { width: 1.8, r: 1 }));
    });
    clearPicks(); pickMark(a, 'A'); pickMark(b, 'B');
  }
  map.addEventListener('click', (ev) => {
    const i = nearest(mapXY(ev), 14);
    if (i < 0) return;
    if (state.pickA === null || state.pickB !== null) {
      state.pickA = i; state.pickB = null; state.plan = null;
      clear(planLayer); clear(planBody); clearPicks(); pickMark(i, 'A');
      planInfo.textContent = 'A = sample ' + D.points[i].index + '; click a second point.';
    } else {
      state.pickB = i;
      showPlan(state.pickA, state.pickB);
    }
  });

  // ---- semantic traversals ------------------------------------------------
  if (D.semantic.length) {
    const sec = htmlEl('section', { id: 'semantic-section' }, null, left);
    htmlEl('h2', {}, 'Semantic traversal of each latent dimension', sec);
    const bar = htmlEl('div', { class: 'controls' }, null, sec);
    const buttons = D.semantic.map((t, d) => {
      const b = htmlEl('button', { type: 'button' }, t.label, bar);
      b.addEventListener('click', () => selectDim(d));
      return b;
    });
    const ctl = htmlEl('div', { class: 'controls' }, null, sec);
    const slider = htmlEl('input', { type: 'range', min: 0, max: 0, step: 1, value: 0, id: 'semantic-slider' }, null, ctl);
    const info = htmlEl('span', { id: 'semantic-info' }, '', ctl);
    const svg = shapeBox(sec, 620, 300);
    svg.setAttribute('id', 'semantic-view');
    htmlEl('p', { class: 'hint' }, 'Grey: the start shape; red: increasing the dimension, blue: decreasing.', sec);
    const views = D.semantic.map((t) => { const c = centroid(t.shapes[t.raw]); return makeView(t.shapes, () => c); });
    const draw = () => {
      const t = D.semantic[state.dim], s = state.step;
      clear(svg);
      drawShape(svg, t.shapes[t.raw], views[state.dim], 620, 300, '#999', { opacity: 0.8, r: 1.4 });
      const off = t.offsets[s];
      const col = off > 0 ? '#d21e1e' : off < 0 ? '#1e50d2' : '#000';
      drawShape(svg, t.shapes[s], views[state.dim], 620, 300, col, { width: 3, r: 1.8 });
      info.textContent = t.label + ': offset ' + (off > 0 ? '+' : '') + fmt(off) + ' (step ' + (s - t.raw) + ')';
    };
    const selectDim = (d) => {
      state.dim = d; state.step = D.semantic[d].raw;
      buttons.forEach((b, i) => b.classList.toggle('on', i === d));
      slider.max = D.semantic[d].shapes.length - 1; slider.value = state.step;
      draw();
    };
    slider.addEventListener('input', () => { state.step = Number(slider.value); draw(); });
    selectDim(0);
  }

  // ---- trajectory player --------------------------------------------------
  if (D.trace) {
    const T = D.trace, n = T.xy.length;
    const sec = htmlEl('section', { id: 'trace-section' }, null, right);
    htmlEl('h2', {}, 'Trajectory player', sec);
    const ctl = htmlEl('div', { class: 'controls' }, null, sec);
    const play = htmlEl('button', { type: 'button', id: 'trace-play' }, 'play', ctl);
    const slider = htmlEl('input', { type: 'range', min: 0, max: n - 1, step: 1, value: 0, id: 'trace-slider' }, null, ctl);
    const speed = htmlEl('select', { id: 'trace-speed' }, null, ctl);
    [1, 4, 16].forEach((s) => htmlEl('option', { value: s }, s + '×', speed));
    const info = htmlEl('p', { class: 'info', id: 'trace-info' }, '', sec);
    const svg = shapeBox(sec, 320, 220);
    svg.setAttribute('id', 'trace-view');
    htmlEl('p', { class: 'hint' }, 'The frame moves over the map (dark red: its episode).', sec);
    const view = makeView(T.shapes, centroid);
    const episodes = [];
    for (let i = 0; i < n; i++) {
      if (i === 0 || T.episode[i] !== T.episode[i - 1]) episodes.push([i, i + 1]);
      else episodes[episodes.length - 1][1] = i + 1;
    }
    const epLine = svgEl('polyline', { fill: 'none', stroke: TRACE, 'stroke-width': 1.6, 'stroke-linejoin': 'round', opacity: 0.85 }, traceLayer);
    const dotOut = svgEl('circle', { r: 7, fill: '#fff' }, traceLayer);
    const dotIn = svgEl('circle', { r: 5, fill: TRACE, id: 'trace-dot' }, traceLayer);
    let shownEp = -1;
    const draw = () => {
      const i = state.frame, e = episodes.findIndex((r) => i >= r[0] && i < r[1]);
      if (e !== shownEp) {
        const [a, b] = episodes[e];
        epLine.setAttribute('points', T.xy.slice(a, b).map((q) => X(q[0]).toFixed(1) + ',' + Y(q[1]).toFixed(1)).join(' '));
        shownEp = e;
      }
      const x = X(T.xy[i][0]), y = Y(T.xy[i][1]);
      for (const d of [dotOut, dotIn]) { d.setAttribute('cx', x); d.setAttribute('cy', y); }
      dotIn.setAttribute('fill', classColour(T.class[i]));
      info.textContent = 'frame ' + i + ' of ' + n + ' · episode ' + (e + 1) + ' of ' + episodes.length +
        ' · t = ' + ((i - episodes[e][0]) / T.fps).toFixed(2) + ' s · predicted ' + className(T.class[i]) +
        (T.truth ? ' (recorded ' + className(T.truth[i]) + ')' : '');
      clear(svg);
      drawShape(svg, T.shapes[i], view, 320, 220, D.shape_kind === 'markers' ? classColour(T.class[i]) : null, { r: 2 });
      slider.value = i;
    };
    let timer = null, acc = 0;
    const stop = () => { if (timer !== null) clearInterval(timer); timer = null; state.playing = false; play.textContent = 'play'; };
    play.addEventListener('click', () => {
      if (timer !== null) { stop(); return; }
      state.playing = true; play.textContent = 'pause';
      if (state.frame >= n - 1) state.frame = 0;
      timer = setInterval(() => {
        acc += T.fps * Number(speed.value) / 30;
        const step = Math.floor(acc);
        acc -= step;
        if (step === 0) return;
        state.frame = Math.min(n - 1, state.frame + step);
        draw();
        if (state.frame >= n - 1) stop();
      }, 1000 / 30);
    });
    slider.addEventListener('input', () => { state.frame = Number(slider.value); draw(); });
    draw();
  }

  // For tests and scripts: where point i is on the screen, and the state.
  window.lasesomExplore = {
    state: state,
    points: D.points.length,
    planEnds: D.plans.map((p) => [p.from, p.to]),
    sampleIndex: (i) => D.points[i].index,
    pointClientXY: (i) => {
      const b = map.getBoundingClientRect();
      return [b.left + pix[i][0] * b.width / MW, b.top + pix[i][1] * b.height / MH];
    },
  };
  document.body.setAttribute('data-ready', '1');
})();
