// The scene graph of one keyframe, drawn in SVG.
//
// Positions are laid out once per sequence (a small Fruchterman-Reingold
// force layout over every object the sequence ever shows, pulled together by
// how often two objects touch), so an object keeps its place from keyframe to
// keyframe and only the contacts change: that is what the eye should follow.

const SVG = "http://www.w3.org/2000/svg";
export const WIDTH = 640;
const PAD = 56;

// 20 distinguishable colours (object classes), all dark enough for white text
// or light enough for dark text; each node's label is drawn beside, in ink.
export const PALETTE = [
  "#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b", "#e377c2",
  "#7f7f7f", "#bcbd22", "#17becf", "#393b79", "#ad494a", "#637939", "#8c6d31",
  "#843c39", "#7b4173", "#3182bd", "#e6550d", "#31a354", "#756bb1",
];

export function colourOf(label, labels) {
  const i = labels.indexOf(label);
  if (i >= 0) return PALETTE[i % PALETTE.length];
  let h = 0;
  for (const c of label) h = (h * 31 + c.charCodeAt(0)) >>> 0;
  return PALETTE[h % PALETTE.length];
}

// Dark or white text, whichever contrasts more with `hex` (WCAG relative luminance).
export function inkOn(hex) {
  const [r, g, b] = [1, 3, 5].map((i) => {
    const c = parseInt(hex.slice(i, i + 2), 16) / 255;
    return c <= 0.03928 ? c / 12.92 : ((c + 0.055) / 1.055) ** 2.4;
  });
  const l = 0.2126 * r + 0.7152 * g + 0.0722 * b;
  return (l + 0.05) / 0.05 > 1.05 / (l + 0.05) ? "#111111" : "#ffffff";
}

const key = (a, b) => (a < b ? `${a}-${b}` : `${b}-${a}`);

// The contacts of a keyframe: undirected pairs whose relation is a real one
// (not a null relation such as no_connection).
export function contacts(keyframe, relations) {
  const out = new Map();
  for (const e of keyframe?.edges ?? []) {
    if (relations && !relations.includes(e.relation)) continue;
    if (e.source === e.target) continue;
    out.set(key(e.source, e.target), [e.source, e.target]);
  }
  return out;
}

// Deterministic positions {id: {x, y}} for every node of the sequence, in a
// view box WIDTH wide and `HEIGHT` high (the drawing's own aspect ratio).
export function layoutSequence(keyframes, relations, HEIGHT = 440, WIDTH = 640) {
  const labels = new Map();
  const weight = new Map();
  for (const kf of keyframes) {
    for (const n of kf.nodes ?? []) labels.set(n.id, n.label);
    for (const [k] of contacts(kf, relations)) weight.set(k, (weight.get(k) ?? 0) + 1);
  }
  const ids = [...labels.keys()].sort((a, b) =>
    labels.get(a) === labels.get(b) ? a - b : labels.get(a) < labels.get(b) ? -1 : 1);
  const n = ids.length;
  const pos = new Map();
  ids.forEach((id, i) => {
    const t = (2 * Math.PI * i) / Math.max(n, 1);
    pos.set(id, { x: Math.cos(t) * 200, y: Math.sin(t) * 200 * (HEIGHT / WIDTH) });
  });
  if (n > 1) {
    const k = Math.sqrt((WIDTH * HEIGHT) / n) * 0.9;
    const springs = [...weight].map(([pair, w]) => {
      const [a, b] = pair.split("-").map(Number);
      return [a, b, 0.4 + 0.3 * Math.log(w)];
    });
    let temp = WIDTH / 6;
    for (let iter = 0; iter < 400; iter++) {
      const disp = new Map(ids.map((id) => [id, { x: 0, y: 0 }]));
      for (let i = 0; i < n; i++) {
        for (let j = i + 1; j < n; j++) {
          const p = pos.get(ids[i]), q = pos.get(ids[j]);
          let dx = p.x - q.x, dy = p.y - q.y;
          let d = Math.hypot(dx, dy);
          if (d < 0.01) { dx = 0.01 * (i + 1); dy = 0.01 * (j + 1); d = Math.hypot(dx, dy); }
          const f = (k * k) / d;
          const di = disp.get(ids[i]), dj = disp.get(ids[j]);
          di.x += (dx / d) * f; di.y += (dy / d) * f;
          dj.x -= (dx / d) * f; dj.y -= (dy / d) * f;
        }
      }
      for (const [a, b, w] of springs) {
        const p = pos.get(a), q = pos.get(b);
        const dx = p.x - q.x, dy = p.y - q.y;
        const d = Math.max(Math.hypot(dx, dy), 0.01);
        const f = ((d * d) / k) * w;
        const da = disp.get(a), db = disp.get(b);
        da.x -= (dx / d) * f; da.y -= (dy / d) * f;
        db.x += (dx / d) * f; db.y += (dy / d) * f;
      }
      for (const id of ids) {
        const p = pos.get(id), v = disp.get(id);
        // gravity keeps objects that never touch anything from drifting off
        v.x -= p.x * 0.6; v.y -= p.y * 0.6 * (WIDTH / HEIGHT);
        const d = Math.max(Math.hypot(v.x, v.y), 0.01);
        p.x += (v.x / d) * Math.min(d, temp);
        p.y += (v.y / d) * Math.min(d, temp);
      }
      temp = Math.max(temp * 0.985, 1);
    }
  }
  // Fit into the view box, then push apart any two nodes closer than a label's width.
  const xs = ids.map((id) => pos.get(id).x), ys = ids.map((id) => pos.get(id).y);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const sx = (WIDTH - 2 * PAD) / Math.max(x1 - x0, 1);
  const sy = (HEIGHT - 2 * PAD) / Math.max(y1 - y0, 1);
  const out = new Map();
  for (const id of ids) {
    const p = pos.get(id);
    out.set(id, {
      x: n === 1 ? WIDTH / 2 : PAD + (p.x - x0) * sx,
      y: n === 1 ? HEIGHT / 2 : PAD + (p.y - y0) * sy,
    });
  }
  const MIN = 64;
  for (let iter = 0; iter < 60; iter++) {
    let moved = false;
    for (let i = 0; i < n; i++) {
      for (let j = i + 1; j < n; j++) {
        const p = out.get(ids[i]), q = out.get(ids[j]);
        let dx = p.x - q.x, dy = (p.y - q.y) * 1.6; // labels sit below: keep rows apart
        let d = Math.hypot(dx, dy);
        if (d >= MIN) continue;
        if (d < 0.01) { dx = 1; dy = 0; d = 1; }
        const push = (MIN - d) / 2;
        p.x += (dx / d) * push; p.y += (dy / d) * push / 1.6;
        q.x -= (dx / d) * push; q.y -= (dy / d) * push / 1.6;
        moved = true;
      }
    }
    for (const id of ids) {
      const p = out.get(id);
      p.x = Math.min(WIDTH - PAD / 1.5, Math.max(PAD / 1.5, p.x));
      p.y = Math.min(HEIGHT - PAD / 1.2, Math.max(PAD / 1.5, p.y));
    }
    if (!moved) break;
  }
  out.height = HEIGHT;
  out.width = WIDTH;
  return out;
}

function el(name, attrs, parent) {
  const node = document.createElementNS(SVG, name);
  for (const [k, v] of Object.entries(attrs)) node.setAttribute(k, v);
  if (parent) parent.appendChild(node);
  return node;
}

// Draw `keyframe` into `svg`; contacts absent from `previous` are marked as
// beginning, those of `previous` gone now as ending. Returns a one-line text
// description (the SVG's accessible name).
export function drawKeyframe(svg, keyframe, previous, layout, { relations, labels }) {
  const title = svg.querySelector("title");
  while (svg.lastChild && svg.lastChild !== title) svg.removeChild(svg.lastChild);
  if (!keyframe) return { summary: "No keyframe yet", changes: [] };
  const now = contacts(keyframe, relations);
  const before = previous ? contacts(previous, relations) : new Map();
  const byId = new Map((keyframe.nodes ?? []).map((node) => [node.id, node]));
  const prevIds = new Map((previous?.nodes ?? []).map((node) => [node.id, node]));
  const edges = el("g", { class: "edges" }, svg);
  const lines = [];
  const HEIGHT = layout.height ?? 440;
  const WIDTH = layout.width ?? 640;
  svg.setAttribute("viewBox", `0 0 ${WIDTH} ${HEIGHT}`);
  const place = (id) => layout.get(id) ?? { x: WIDTH / 2, y: HEIGHT / 2 };
  for (const [k, [a, b]] of before) {
    if (now.has(k)) continue;
    const p = place(a), q = place(b);
    el("line", { x1: p.x, y1: p.y, x2: q.x, y2: q.y, class: "e-end" }, edges);
    lines.push({ kind: "ends", text: `${describe(prevIds.get(a) ?? byId.get(a))} – ${describe(prevIds.get(b) ?? byId.get(b))}` });
  }
  for (const [k, [a, b]] of now) {
    const p = place(a), q = place(b);
    const begins = previous !== null && !before.has(k);
    el("line", { x1: p.x, y1: p.y, x2: q.x, y2: q.y, class: begins ? "e-begin" : "e-touch" }, edges);
    if (begins) lines.push({ kind: "begins", text: `${describe(byId.get(a))} – ${describe(byId.get(b))}` });
  }
  const nodes = el("g", { class: "nodes" }, svg);
  for (const node of keyframe.nodes ?? []) {
    const p = place(node.id);
    const g = el("g", { class: prevIds.has(node.id) || !previous ? "node" : "node appears",
      transform: `translate(${p.x.toFixed(1)},${p.y.toFixed(1)})` }, nodes);
    g.dataset.id = node.id;
    g.dataset.label = node.label;
    const fill = colourOf(node.label, labels);
    el("circle", { r: 17, fill }, g);
    const id = el("text", { class: "nid", y: 4.5, fill: inkOn(fill) }, g);
    id.textContent = node.id;
    const t = el("text", { class: "nlabel", y: 35 }, g);
    t.textContent = node.label;
  }
  for (const node of keyframe.nodes ?? []) {
    if (previous && !prevIds.has(node.id)) lines.push({ kind: "appears", text: describe(node) });
  }
  for (const node of previous?.nodes ?? []) {
    if (!byId.has(node.id)) lines.push({ kind: "leaves", text: describe(node) });
  }
  const summary = `${keyframe.nodes?.length ?? 0} objects, ${now.size} contacts` +
    (lines.length ? `; ${lines.map((c) => `${c.text} ${c.kind}`).join("; ")}` : "");
  title.textContent = summary;
  return { summary, changes: lines, contacts: now.size };
}

const describe = (node) => (node ? `${node.label} ${node.id}` : "?");
