// amorsyn studio: figures with scale. A tab draws through a painter, so that the same drawing
// goes to its canvas and, for export, to an SVG file.
"use strict";

const draw = {};
window.draw = draw;

// Colours on white: text at least 4.5:1, lines and shapes at least 3:1 (WCAG AA).
draw.colors = {
  ink: "#1a1a1a", muted: "#595959", rest: "#8a8a8a", grid: "#e3e3e3", gridMajor: "#c4c4c4",
  blue: "#1f5fa0", red: "#c0282d", orange: "#a85400", obstacle: "#4d4d4d", area: "#6b6b6b",
  outside: "#f1f1f1", target: "#1a1a1a", bed: "#2f6f3e",
};

// A view maps world (x, y up) into the plot box of a canvas (its size less the margins for axes),
// the same scale on both axes, centred.
draw.view = function (width, height, box, margin = { l: 52, r: 14, t: 14, b: 42 }) {
  const [x0, x1, y0, y1] = box;
  const w = width - margin.l - margin.r, h = height - margin.t - margin.b;
  const s = Math.min(w / (x1 - x0), h / (y1 - y0));
  const ox = margin.l + (w - s * (x1 - x0)) / 2, oy = margin.t + (h - s * (y1 - y0)) / 2;
  return {
    s, width, height, box,
    plot: [ox, oy, s * (x1 - x0), s * (y1 - y0)],
    px: (x) => ox + (x - x0) * s, py: (y) => oy + (y1 - y) * s,
    wx: (px) => (px - ox) / s + x0, wy: (py) => y1 - (py - oy) / s,
  };
};

function styleOf(st) { return Object.assign({ color: null, fill: null, width: 1, dash: [], close: false }, st); }

// The canvas painter: pixel coordinates, a white background.
draw.canvasPainter = function (canvas) {
  const ctx = canvas.getContext("2d");
  ctx.setTransform(1, 0, 0, 1, 0, 0);
  ctx.fillStyle = "#fff"; ctx.fillRect(0, 0, canvas.width, canvas.height);
  const stroke = (st) => {
    if (st.fill) { ctx.fillStyle = st.fill; ctx.fill(st.rule || "nonzero"); }
    if (st.color) { ctx.strokeStyle = st.color; ctx.lineWidth = st.width; ctx.setLineDash(st.dash); ctx.stroke(); }
  };
  return {
    paths(list, style) {
      const st = styleOf(style);
      ctx.save(); ctx.beginPath();
      for (const pts of list) {
        pts.forEach(([x, y], i) => (i ? ctx.lineTo(x, y) : ctx.moveTo(x, y)));
        if (st.close) ctx.closePath();
      }
      stroke(st); ctx.restore();
    },
    circle(x, y, r, style) {
      const st = styleOf(style);
      ctx.save(); ctx.beginPath(); ctx.arc(x, y, r, 0, 2 * Math.PI); stroke(st); ctx.restore();
    },
    text(x, y, s, style = {}) {
      ctx.save();
      ctx.font = `${style.weight || "normal"} ${style.size || 12}px system-ui, sans-serif`;
      ctx.fillStyle = style.color || draw.colors.ink;
      ctx.textAlign = style.align || "left"; ctx.textBaseline = style.baseline || "alphabetic";
      if (style.rotate) { ctx.translate(x, y); ctx.rotate(style.rotate); ctx.fillText(s, 0, 0); } else ctx.fillText(s, x, y);
      ctx.restore();
    },
  };
};

// The SVG painter: the same calls written as SVG elements.
draw.svgPainter = function (width, height) {
  const parts = [`<rect width="${width}" height="${height}" fill="#fff"/>`];
  const esc = (s) => String(s).replace(/&/g, "&amp;").replace(/</g, "&lt;").replace(/>/g, "&gt;");
  const attrs = (st) => [
    `fill="${st.fill || "none"}"`, st.rule === "evenodd" ? 'fill-rule="evenodd"' : "",
    st.color ? `stroke="${st.color}" stroke-width="${st.width}"` : "",
    st.dash.length ? `stroke-dasharray="${st.dash.join(" ")}"` : "",
  ].join(" ");
  const f = (x) => x.toFixed(2);
  return {
    paths(list, style) {
      const st = styleOf(style);
      const d = list.map((pts) => pts.map(([x, y], i) => `${i ? "L" : "M"}${f(x)} ${f(y)}`).join("") + (st.close ? "Z" : "")).join("");
      if (d) parts.push(`<path d="${d}" ${attrs(st)} stroke-linejoin="round"/>`);
    },
    circle(x, y, r, style) { parts.push(`<circle cx="${f(x)}" cy="${f(y)}" r="${f(r)}" ${attrs(styleOf(style))}/>`); },
    text(x, y, s, style = {}) {
      const anchor = { left: "start", center: "middle", right: "end" }[style.align || "left"];
      const base = { top: "hanging", middle: "central" }[style.baseline] || "auto";
      const rot = style.rotate ? ` transform="rotate(${(style.rotate * 180) / Math.PI} ${f(x)} ${f(y)})"` : "";
      parts.push(`<text x="${f(x)}" y="${f(y)}" font-family="system-ui, sans-serif" font-size="${style.size || 12}" ` +
        `font-weight="${style.weight || "normal"}" fill="${style.color || draw.colors.ink}" text-anchor="${anchor}" dominant-baseline="${base}"${rot}>${esc(s)}</text>`);
    },
    toString() {
      return `<svg xmlns="http://www.w3.org/2000/svg" width="${width}" height="${height}" viewBox="0 0 ${width} ${height}">\n${parts.join("\n")}\n</svg>\n`;
    },
  };
};

// A polyline in world coordinates.
draw.polyline = function (p, v, points, style) {
  if (points && points.length >= 2) p.paths([points.map(([x, y]) => [v.px(x), v.py(y)])], style);
};

// A round step for ticks: about `target` ticks across `span`.
draw.tickStep = function (span, target = 8) {
  const raw = span / target, pow = 10 ** Math.floor(Math.log10(raw));
  return [1, 2, 5, 10].map((m) => m * pow).find((s) => s >= raw);
};

function ticks(lo, hi, step) {
  const out = [];
  for (let t = Math.ceil(lo / step - 1e-9) * step; t <= hi + 1e-9; t += step) out.push(Math.abs(t) < 1e-12 ? 0 : t);
  return out;
}

// Axes on the plot box: frame, ticks every `step` with labels, and the axis titles with units.
draw.axes = function (p, v, { xlabel, ylabel, step }) {
  const [ox, oy, w, h] = v.plot, c = draw.colors;
  const [x0, x1, y0, y1] = v.box;
  const st = step || draw.tickStep(Math.max(x1 - x0, y1 - y0));
  const digits = st < 1 ? Math.ceil(-Math.log10(st)) : 0;
  p.paths([[[ox, oy], [ox + w, oy], [ox + w, oy + h], [ox, oy + h]]], { color: c.muted, width: 1, close: true });
  const marks = [];
  for (const t of ticks(x0, x1, st)) {
    marks.push([[v.px(t), oy + h], [v.px(t), oy + h + 5]]);
    p.text(v.px(t), oy + h + 17, t.toFixed(digits), { color: c.muted, align: "center", size: 11 });
  }
  for (const t of ticks(y0, y1, st)) {
    marks.push([[ox - 5, v.py(t)], [ox, v.py(t)]]);
    p.text(ox - 8, v.py(t) + 4, t.toFixed(digits), { color: c.muted, align: "right", size: 11 });
  }
  p.paths(marks, { color: c.muted, width: 1 });
  p.text(ox + w / 2, v.height - 6, xlabel, { color: c.ink, align: "center", size: 12 });
  p.text(13, oy + h / 2, ylabel, { color: c.ink, align: "center", size: 12, rotate: -Math.PI / 2 });
};

// Grid lines every `step` (and darker every `major`) inside a world box.
draw.grid = function (p, v, box, step, major) {
  const [x0, x1, y0, y1] = box, minor = [], majors = [];
  for (const t of ticks(x0, x1, step)) (Math.abs(t / major - Math.round(t / major)) < 1e-9 ? majors : minor).push([[v.px(t), v.py(y0)], [v.px(t), v.py(y1)]]);
  for (const t of ticks(y0, y1, step)) (Math.abs(t / major - Math.round(t / major)) < 1e-9 ? majors : minor).push([[v.px(x0), v.py(t)], [v.px(x1), v.py(t)]]);
  p.paths(minor, { color: draw.colors.grid, width: 1 });
  p.paths(majors, { color: draw.colors.gridMajor, width: 1 });
};

// The world outside `box` shaded, and the box's edge dashed: the area a goal may lie in.
draw.allowedArea = function (p, v, box) {
  const [ox, oy, w, h] = v.plot, [x0, x1, y0, y1] = box;
  const outer = [[ox, oy], [ox + w, oy], [ox + w, oy + h], [ox, oy + h]];
  const inner = [[v.px(x0), v.py(y0)], [v.px(x1), v.py(y0)], [v.px(x1), v.py(y1)], [v.px(x0), v.py(y1)]];
  p.paths([outer, inner], { fill: draw.colors.outside, close: true, rule: "evenodd" });
  p.paths([inner], { color: draw.colors.area, width: 1, dash: [5, 4], close: true });
};

draw.length = function (points) {
  let total = 0;
  for (let i = 1; i < (points || []).length; i += 1) total += Math.hypot(points[i][0] - points[i - 1][0], points[i][1] - points[i - 1][1]);
  return total;
};

draw.clamp = (x, lo, hi) => Math.min(hi, Math.max(lo, x));

// Export: the canvas as PNG, the same drawing as SVG.
draw.save = function (name, blob) {
  const url = URL.createObjectURL(blob);
  const a = document.createElement("a");
  a.href = url; a.download = name; document.body.appendChild(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
};
draw.exportButtons = function (prefix, canvas, render) {
  document.getElementById(`${prefix}-png`).addEventListener("click", () => canvas.toBlob((b) => draw.save(`${prefix}-figure.png`, b), "image/png"));
  document.getElementById(`${prefix}-svg`).addEventListener("click", () => {
    const p = draw.svgPainter(canvas.width, canvas.height);
    render(p);
    draw.save(`${prefix}-figure.svg`, new Blob([p.toString()], { type: "image/svg+xml" }));
  });
};

// Undo and redo over snapshots of a tab's input.
draw.History = class {
  constructor(undoButton, redoButton, apply) {
    Object.assign(this, { past: [], future: [], current: null, apply, undoButton, redoButton });
    undoButton.addEventListener("click", () => this.undo());
    redoButton.addEventListener("click", () => this.redo());
  }
  push(state) {
    const json = JSON.stringify(state);
    if (this.current !== null && json === JSON.stringify(this.current)) return;
    if (this.current !== null) this.past.push(this.current);
    this.current = JSON.parse(json); this.future = []; this.buttons();
  }
  undo() { if (this.past.length) { this.future.push(this.current); this.current = this.past.pop(); this.buttons(); this.apply(this.current); } }
  redo() { if (this.future.length) { this.past.push(this.current); this.current = this.future.pop(); this.buttons(); this.apply(this.current); } }
  buttons() { this.undoButton.disabled = !this.past.length; this.redoButton.disabled = !this.future.length; }
};
