// amorsyn studio, fiber-planning tab: a target drawn on the printer's bed (millimetres, with a grid)
// or uploaded, planned by the shipped encoder; any change of units, material or printer plans it again.
"use strict";

(() => {
  const fb = studio.fiber, c = draw.colors;
  const canvas = document.getElementById("fiber-canvas");
  const $ = (id) => document.getElementById(id);
  const MM_PER = { mm: 1, cm: 10, in: 25.4, unit: 100 }; // millimetres per unit of a file
  const DRAWING_AREA = [250, 160]; // mm, without a printer profile
  fb.printers = {};
  fb.source = null; // {kind: "points", points (mm)} or {kind: "file", name, text}

  const EXAMPLES = [
    ["sine wave, 180 mm across", () => range(120).map((s) => [20 + 180 * s, 80 + 30 * Math.sin(2 * Math.PI * s)])],
    ["arc, radius 60 mm", () => range(90).map((s) => [110 - 60 * Math.cos(Math.PI * s), 40 + 60 * Math.sin(Math.PI * s)])],
    ["zigzag, four legs", () => [[20, 40], [65, 120], [110, 40], [155, 120], [200, 40]]],
    ["spiral, one and a half turns", () => range(150).map((s) => { const a = 3 * Math.PI * s, r = 12 + 50 * s; return [110 + r * Math.cos(a), 80 + r * Math.sin(a)]; })],
  ];
  function range(n) { return Array.from({ length: n }, (_, i) => i / (n - 1)); }

  const units = () => $("fiber-units").value;
  const bed = () => { const p = fb.printers[$("fiber-printer").value]; return p ? p.bed : DRAWING_AREA; };
  const toMM = (points, u) => (points || []).map(([x, y]) => [x * MM_PER[u], y * MM_PER[u]]);

  // The view: the bed with a margin, widened to show every curve of the answer.
  function makeView() {
    const [w, h] = bed();
    let [x0, x1, y0, y1] = [-4, w + 4, -4, h + 4];
    const a = fb.last;
    const curves = a ? [a.target, a.path, a.planned, a.unplanned].map((k) => toMM(k, a.units)) : [];
    if (fb.source && fb.source.kind === "points") curves.push(fb.source.points);
    for (const [x, y] of curves.flat()) { x0 = Math.min(x0, x - 4); x1 = Math.max(x1, x + 4); y0 = Math.min(y0, y - 4); y1 = Math.max(y1, y + 4); }
    fb.view = draw.view(canvas.width, canvas.height, [x0, x1, y0, y1]);
  }
  makeView();

  function render(p) {
    const v = fb.view, [w, h] = bed(), a = fb.last, current = fb.isCurrent();
    draw.grid(p, v, [0, w, 0, h], 10, 50);
    p.paths([[[v.px(0), v.py(0)], [v.px(w), v.py(0)], [v.px(w), v.py(h)], [v.px(0), v.py(h)]]], { color: c.bed, width: 2, close: true });
    const printer = $("fiber-printer").value;
    p.text(v.px(0) + 6, v.py(h) + 16, printer ? `bed of ${printer}: ${w} x ${h} mm` : `drawing area ${w} x ${h} mm (no printer chosen)`, { color: c.bed, size: 12 });
    draw.axes(p, v, { xlabel: "x (mm on the bed; grid 10 mm)", ylabel: "y (mm)", step: draw.tickStep(Math.max(v.box[1] - v.box[0], v.box[3] - v.box[2]), 6) });
    if (fb.stroke) draw.polyline(p, v, fb.stroke, { color: c.ink, width: 1.5, dash: [6, 4] });
    if (!a || fb.stroke) return;
    const faded = !current;
    draw.polyline(p, v, toMM(a.target, a.units), { color: c.ink, width: 1.5, dash: [6, 4] });
    draw.polyline(p, v, toMM(a.unplanned, a.units), { color: faded ? c.rest : c.orange, width: 2 });
    draw.polyline(p, v, toMM(a.path, a.units), { color: faded ? c.rest : c.red, width: 1.5 });
    draw.polyline(p, v, toMM(a.planned, a.units), { color: faded ? c.rest : c.blue, width: 2.5, dash: faded ? [3, 3] : [] });
    if (faded) p.text(v.plot[0] + 8, v.plot[1] + 18, fb.inFlight ? "planning..." : "out of date", { color: c.muted, weight: "bold", size: 13 });
  }
  function redraw() {
    render(draw.canvasPainter(canvas));
    const a = fb.last;
    canvas.setAttribute("aria-label", a ? `Fiber planning drawing: target of ${studio.fmt(draw.length(toMM(a.target, a.units)), 1)} mm on the bed, planned path and both fibers` : "Fiber planning drawing: the bed, no target yet");
  }
  fb.redraw = redraw;

  // ---- the request ------------------------------------------------------------------------------------
  function request() {
    if (!fb.source) return null;
    const u = units();
    const body = fb.source.kind === "points"
      ? { points: fb.source.points.map(([x, y]) => [x / MM_PER[u], y / MM_PER[u]]), units: u }
      : { file: { name: fb.source.name, text: fb.source.text }, units: u };
    body.material = $("fiber-material").value;
    if ($("fiber-printer").value) body.printer = $("fiber-printer").value;
    return body;
  }
  fb.isCurrent = () => Boolean(fb.last) && !fb.error && JSON.stringify(fb.lastBody) === JSON.stringify(request());

  function downloads(on) { $("download-csv").disabled = !on; $("download-gcode").disabled = !on; }

  async function plan() {
    const body = request();
    if (!body) return;
    if (fb.inFlight) { fb.pending = true; return; }
    fb.inFlight = true; fb.pending = false; fb.requests += 1;
    studio.mark("fiber", "pending"); downloads(false); redraw();
    const t0 = performance.now();
    try {
      const a = await studio.api("/api/plan", body);
      fb.last = a; fb.lastBody = body; fb.error = false; fb.answers += 1;
      const length = draw.length(a.target);
      studio.show("fiber-chamfer-planned", `${studio.fmt(a.chamfer_planned, 3)} ${a.units}`, a.chamfer_planned);
      studio.show("fiber-chamfer-unplanned", `${studio.fmt(a.chamfer_unplanned, 3)} ${a.units}`, a.chamfer_unplanned);
      studio.show("fiber-target-length", `${studio.fmt(length, 2)} ${a.units}`, length);
      studio.show("fiber-points", String(a.n_points));
      studio.show("fiber-time", studio.ms((performance.now() - t0) / 1000));
      studio.show("fiber-length", `${studio.fmt(length * MM_PER[a.units], 1)} mm`);
      studio.show("fiber-error", "");
      studio.show("fiber-summary", `Planned: Chamfer distance ${studio.fmt(a.chamfer_planned, 3)} ${a.units} (printing the target itself: ${studio.fmt(a.chamfer_unplanned, 3)} ${a.units}).`);
    } catch (e) {
      fb.error = true;
      studio.show("fiber-error", e.message);
    } finally {
      fb.inFlight = false;
      if (fb.pending) plan();
      else {
        const current = fb.isCurrent();
        // no download of a program planned for other settings than those on the page
        downloads(current);
        studio.mark("fiber", fb.error ? "error" : current ? "current" : "stale");
        makeView(); redraw();
      }
    }
  }

  function setSource(source, remember = true) {
    fb.source = source;
    if (remember) edits.push(source);
    studio.saveURL(); makeView(); plan();
  }
  const edits = new draw.History($("fiber-undo"), $("fiber-redo"), (s) => setSource(s, false));

  // ---- drawing with the pointer: clamped to the bed, its length live ----------------------------------------
  function bedPoint(event) {
    const r = canvas.getBoundingClientRect(), v = fb.view, [w, h] = bed();
    const px = ((event.clientX - r.left) * canvas.width) / r.width, py = ((event.clientY - r.top) * canvas.height) / r.height;
    return [draw.clamp(v.wx(px), 0, w), draw.clamp(v.wy(py), 0, h)].map((x) => Math.round(x * 100) / 100);
  }
  canvas.addEventListener("pointerdown", (event) => {
    canvas.setPointerCapture(event.pointerId);
    fb.stroke = [bedPoint(event)]; fb.drawing = true;
    studio.show("fiber-length", "0.0 mm"); redraw();
  });
  canvas.addEventListener("pointermove", (event) => {
    if (!fb.drawing) return;
    const p = bedPoint(event), q = fb.stroke[fb.stroke.length - 1];
    if (Math.hypot(p[0] - q[0], p[1] - q[1]) >= 0.5) {
      fb.stroke.push(p);
      studio.show("fiber-length", `${studio.fmt(draw.length(fb.stroke), 1)} mm`); redraw();
    }
  });
  const finish = () => {
    if (!fb.drawing) return;
    fb.drawing = false;
    const stroke = fb.stroke; fb.stroke = null;
    if (stroke.length >= 2) setSource({ kind: "points", points: stroke });
    else redraw();
  };
  canvas.addEventListener("pointerup", finish);
  canvas.addEventListener("pointercancel", finish);

  $("fiber-file").addEventListener("change", async (event) => {
    const file = event.target.files[0];
    if (!file) return;
    setSource({ kind: "file", name: file.name, text: await file.text() });
  });
  // A new unit, material or printer plans the last target again.
  for (const id of ["fiber-units", "fiber-material", "fiber-printer"]) {
    $(id).addEventListener("change", () => { studio.saveURL(); makeView(); if (fb.source) plan(); else redraw(); });
  }
  const examples = $("fiber-example");
  EXAMPLES.forEach(([name], i) => examples.add(new Option(name, String(i))));
  examples.addEventListener("change", () => {
    if (examples.value === "") return;
    const points = EXAMPLES[Number(examples.value)][1]().map(([x, y]) => [Math.round(x * 100) / 100, Math.round(y * 100) / 100]);
    examples.value = "";
    setSource({ kind: "points", points });
  });
  draw.exportButtons("fiber", canvas, render);
  $("download-csv").addEventListener("click", () => draw.save("extruder_path.csv", new Blob([fb.last.csv], { type: "text/csv" })));
  $("download-gcode").addEventListener("click", () => draw.save(fb.last.printer ? `job-${fb.last.printer}.gcode` : "extruder_path.gcode", new Blob([fb.last.gcode], { type: "text/plain" })));

  // ---- the state in the URL (a drawn curve too, up to 400 points; an uploaded file is not kept) -----------------
  let saved = null;
  studio.tabs.fiber = {
    save(params) {
      params.set("material", $("fiber-material").value); params.set("units", units());
      if ($("fiber-printer").value) params.set("printer", $("fiber-printer").value);
      else if (saved && saved.printer && !fb.printersLoaded) params.set("printer", saved.printer);
      if (fb.source && fb.source.kind === "points" && fb.source.points.length <= 400) {
        params.set("curve", fb.source.points.map(([x, y]) => `${x.toFixed(1)}_${y.toFixed(1)}`).join("~"));
      }
    },
    load(params) {
      saved = { printer: params.get("printer") };
      for (const [key, id] of [["material", "fiber-material"], ["units", "fiber-units"]]) {
        if ([...$(id).options].some((o) => o.value === params.get(key))) $(id).value = params.get(key);
      }
      const curve = (params.get("curve") || "").split("~").map((p) => p.split("_").map(Number)).filter((p) => p.length === 2 && p.every(Number.isFinite));
      if (curve.length >= 2) fb.source = { kind: "points", points: curve };
    },
    async start() {
      makeView(); redraw();
      try {
        for (const p of (await studio.api("/api/printers")).printers) {
          fb.printers[p.name] = p;
          const option = new Option(`${p.name} (bed ${p.bed[0]} x ${p.bed[1]} ${p.units})`, p.name);
          option.title = p.description; $("fiber-printer").add(option);
        }
        if (saved && fb.printers[saved.printer]) $("fiber-printer").value = saved.printer;
      } catch (e) { studio.show("fiber-error", e.message); }
      fb.printersLoaded = true;
      if (fb.source) edits.push(fb.source);
      makeView(); redraw();
      if (fb.source) await plan();
    },
    shown: redraw,
  };
})();
