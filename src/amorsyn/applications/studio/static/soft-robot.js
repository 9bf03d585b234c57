// amorsyn studio, soft-robot tab: move the target and obstacle (pointer, keyboard or x/y fields,
// clamped to the area the server accepts, which is drawn), see the design, its FEM realization and
// its verdict by the problem's success test.
"use strict";

(() => {
  const sr = studio.soft, c = draw.colors;
  const canvas = document.getElementById("sr-canvas");
  const $ = (id) => document.getElementById(id);
  let area = [[-11, -5], [11, 12]]; // the server's SOFT_ROBOT_AREA replaces it at start
  sr.target = [3.0, 8.0];
  sr.obstacle = [-0.53, 4.43];
  sr.moving = "target";

  function makeView() {
    const [[x0, y0], [x1, y1]] = area;
    sr.view = draw.view(canvas.width, canvas.height, [x0 - 0.4, x1 + 0.4, y0 - 0.4, y1 + 0.4]);
  }
  makeView();

  const round = (x) => Math.round(x * 1000) / 1000;
  function clampPoint([x, y]) {
    const [[x0, y0], [x1, y1]] = area;
    return [round(draw.clamp(x, x0, x1)), round(draw.clamp(y, y0, y1))];
  }

  const EXAMPLES = [
    ["target up right, obstacle on the left", [3.0, 8.0], [-3.0, 4.0]],
    ["target to the left, obstacle in between", [-4.0, 7.0], [-1.8, 5.0]],
    ["target low on the right", [6.0, 3.5], [2.0, 6.5]],
    ["nearly straight up, obstacle beside", [0.5, 9.6], [2.4, 6.0]],
    ["bend far to the left", [-7.0, 4.0], [-3.0, 8.5]],
  ];

  // ---- the request the page's inputs make (a plain-words error for a bad field) -------------------
  function mode() { return document.querySelector("input[name=sr-mode]:checked").value; }
  function request() {
    const body = { target: sr.target, obstacle: sr.obstacle, mode: mode(), model: $("sr-model").value };
    if (body.mode === "refine") body.refine_steps = studio.numberInput("sr-steps", "BFGS steps", 1, 50, true);
    if (body.mode === "verify") {
      body.budget_sims = studio.numberInput("sr-budget-sims", "true simulations", 1, 20, true);
      body.budget_seconds = studio.numberInput("sr-budget-seconds", "seconds", 0.05, 2);
    }
    return body;
  }
  function currentRequest() { try { return JSON.stringify(request()); } catch (e) { return null; } }
  sr.isCurrent = () => Boolean(sr.last) && !sr.error && JSON.stringify(sr.lastRequest) === currentRequest();

  // ---- drawing ----------------------------------------------------------------------------------------
  function mesh(p, vertices, style) {
    const v = sr.view;
    p.paths(sr.mesh.triangles.map((t) => t.map((k) => [v.px(vertices[k][0]), v.py(vertices[k][1])])), { ...style, close: true });
  }

  function render(p) {
    const v = sr.view, a = sr.last, current = sr.isCurrent();
    draw.allowedArea(p, v, [area[0][0], area[1][0], area[0][1], area[1][1]]);
    draw.axes(p, v, { xlabel: "x (robot units; the robot is 10 tall)", ylabel: "y (robot units)", step: 2 });
    const radius = a ? a.obstacle_radius : 0.9;
    const hit = current && a && a.solved && !a.clear;
    p.circle(v.px(sr.obstacle[0]), v.py(sr.obstacle[1]), radius * v.s, {
      fill: hit ? "rgba(192,40,45,0.22)" : "rgba(77,77,77,0.18)", color: hit ? c.red : c.obstacle, width: 2,
    });
    if (sr.mesh) mesh(p, sr.mesh.rest, { color: c.rest, width: 0.6 });
    let drawn = "none", label = null;
    if (sr.mesh && a && a.realization) {
      drawn = !current ? "stale" : a.success ? "passed" : "failed";
      const style = { passed: { color: c.blue, width: 0.9 }, failed: { color: c.red, width: 0.9, dash: [4, 3] }, stale: { color: c.rest, width: 0.8, dash: [2, 3] } }[drawn];
      mesh(p, a.realization, style);
      const tip = a.realization[sr.mesh.tip];
      p.circle(v.px(tip[0]), v.py(tip[1]), 4, { fill: c.orange });
      if (drawn === "stale") label = [sr.inFlight ? "updating..." : "out of date", c.muted];
      else label = [`${a.success ? "PASSED" : "FAILED"}: ${reason(a)}`, a.success ? c.blue : c.red];
    } else if (a && !a.realization) {
      drawn = "unsolved"; label = ["FAILED: the FEM did not converge for this design", c.red];
    }
    if (label) p.text(v.plot[0] + 8, v.plot[1] + 18, label[0], { color: label[1], weight: "bold", size: 13 });
    const [tx, ty] = [v.px(sr.target[0]), v.py(sr.target[1])];
    p.paths([[[tx - 8, ty - 8], [tx + 8, ty + 8]], [[tx - 8, ty + 8], [tx + 8, ty - 8]]], { color: c.target, width: 3 });
    const [sx, sy] = sr.moving === "target" ? [tx, ty] : [v.px(sr.obstacle[0]), v.py(sr.obstacle[1])];
    const ring = sr.moving === "target" ? 13 : radius * v.s + 5;
    p.circle(sx, sy, ring, { color: document.activeElement === canvas ? c.ink : c.rest, width: 1.5, dash: [3, 3] });
    return drawn;
  }
  function redraw() {
    sr.drawn = render(draw.canvasPainter(canvas));
    const [t, o] = [sr.target, sr.obstacle].map(([x, y]) => `(${x.toFixed(2)}, ${y.toFixed(2)})`);
    canvas.setAttribute("aria-label", `Soft robot drawing: target at ${t}, obstacle at ${o}; the arrow keys move the ${sr.moving}`);
  }
  sr.redraw = redraw;

  function reason(a) {
    const tip = `tip ${studio.fmt(a.tip_distance, 4)} from the target`;
    if (!a.solved) return "the FEM did not converge for this design";
    if (!a.clear) return `touches the obstacle (clearance ${studio.fmt(a.clearance, 3)} < ${a.obstacle_radius})`;
    return a.success ? `${tip}, clear of the obstacle` : `${tip}, more than ${a.tip_tolerance}`;
  }

  // ---- the answer -------------------------------------------------------------------------------------
  function showAnswer(a, roundTrip) {
    const yesNo = (x) => (x ? "yes" : "no");
    $("sr-verdict-line").textContent = `${a.success ? "\u2713 Success" : "\u2717 Failed"}: ${reason(a)}`;
    $("sr-verdict-line").className = `verdict ${a.success ? "ok" : "bad"}`;
    $("sr-verdict-line").dataset.value = String(a.success);
    studio.show("sr-success", yesNo(a.success), a.success);
    $("sr-success").className = a.success ? "ok" : "bad";
    studio.show("sr-clear", yesNo(a.clear), a.clear);
    studio.show("sr-tolerance", String(a.tip_tolerance));
    studio.show("sr-radius", String(a.obstacle_radius));
    studio.show("sr-clearance", studio.fmt(a.clearance), a.clearance);
    studio.show("sr-tip", studio.fmt(a.tip_distance), a.tip_distance);
    const v = a.verification || null;
    studio.show("sr-verdict", v ? v.verdict + (v.stopped ? ` (${v.stopped})` : "") : "-", v ? v.verdict : null);
    $("sr-verdict").className = v ? (v.verdict === "passed" ? "ok" : "bad") : "";
    studio.show("sr-rung", v ? v.rung : "-", v ? v.rung : null);
    studio.show("sr-sims", v ? `${v.simulations} of ${v.budget.simulations}` : "-", v ? v.simulations : null);
    studio.show("sr-cost", v && v.true_cost !== null ? studio.fmt(v.true_cost, 5) : "-", v ? v.true_cost : null);
    studio.show("sr-time-verify", v ? studio.ms(v.seconds) : "-", v ? v.seconds : null);
    studio.show("sr-time-synthesize", studio.ms(a.seconds.synthesize));
    studio.show("sr-time-simulate", studio.ms(a.seconds.simulate));
    studio.show("sr-time-roundtrip", studio.ms(roundTrip), roundTrip);
    studio.show("sr-summary", `${a.success ? "Success" : "Failed"}: ${reason(a)}.`);
    $("sr-design").disabled = false;
  }

  // One request in flight; moves made meanwhile are coalesced into the next one.
  async function send() {
    let body;
    try { body = request(); } catch (e) {
      sr.error = true; studio.show("sr-error", e.message); studio.mark("sr", "error"); redraw(); return;
    }
    if (sr.inFlight) { sr.pending = true; return; }
    sr.inFlight = true; sr.pending = false; sr.requests += 1;
    studio.mark("sr", "pending"); redraw();
    const t0 = performance.now();
    try {
      const answer = await studio.api("/api/soft-robot", body);
      sr.last = answer; sr.lastRequest = body; sr.answers += 1; sr.error = false;
      showAnswer(answer, (performance.now() - t0) / 1000);
      studio.show("sr-error", "");
    } catch (e) {
      sr.error = true; sr.failedRequest = body;
      studio.show("sr-error", e.message);
    } finally {
      sr.inFlight = false;
      if (sr.pending) send();
      else { studio.mark("sr", sr.error ? "error" : sr.isCurrent() ? "current" : "stale"); redraw(); }
    }
  }

  function syncFields() {
    for (const which of ["target", "obstacle"]) {
      $(`sr-${which}-x`).value = sr[which][0].toFixed(2);
      $(`sr-${which}-y`).value = sr[which][1].toFixed(2);
    }
    document.querySelector(`input[name=sr-move][value=${sr.moving}]`).checked = true;
  }
  function changed() { syncFields(); studio.saveURL(); redraw(); send(); }
  function move(which, point) { sr[which] = clampPoint(point); changed(); }
  function select(which) { sr.moving = which; syncFields(); redraw(); }
  const remember = () => edits.push({ target: sr.target, obstacle: sr.obstacle });
  const edits = new draw.History($("sr-undo"), $("sr-redo"), (s) => { sr.target = s.target; sr.obstacle = s.obstacle; changed(); });

  // ---- pointer, keyboard, fields ------------------------------------------------------------------------
  function worldPoint(event) {
    const r = canvas.getBoundingClientRect();
    const px = ((event.clientX - r.left) * canvas.width) / r.width, py = ((event.clientY - r.top) * canvas.height) / r.height;
    return [sr.view.wx(px), sr.view.wy(py)];
  }
  canvas.addEventListener("pointerdown", (event) => {
    const [x, y] = worldPoint(event);
    const dTarget = Math.hypot(x - sr.target[0], y - sr.target[1]);
    const dObstacle = Math.hypot(x - sr.obstacle[0], y - sr.obstacle[1]);
    const radius = sr.last ? sr.last.obstacle_radius : 0.9;
    // at least 22 CSS pixels around each, so that a finger on a phone-sized drawing finds them
    const r = canvas.getBoundingClientRect(), reach = (22 * canvas.width) / r.width / sr.view.s;
    sr.dragging = dTarget < Math.max(0.7, reach) ? "target" : dObstacle < Math.max(radius + 0.2, reach) ? "obstacle" : null;
    if (sr.dragging) { select(sr.dragging); canvas.setPointerCapture(event.pointerId); }
  });
  canvas.addEventListener("pointermove", (event) => { if (sr.dragging) move(sr.dragging, worldPoint(event)); });
  const release = () => { if (sr.dragging) { sr.dragging = null; remember(); } };
  canvas.addEventListener("pointerup", release);
  canvas.addEventListener("pointercancel", release);
  canvas.addEventListener("keydown", (event) => {
    const key = event.key.toLowerCase();
    if ((event.ctrlKey || event.metaKey) && key === "z") { event.preventDefault(); event.shiftKey ? edits.redo() : edits.undo(); return; }
    if ((event.ctrlKey || event.metaKey) && key === "y") { event.preventDefault(); edits.redo(); return; }
    if (key === "t" || key === "o") { select(key === "t" ? "target" : "obstacle"); return; }
    const step = event.shiftKey ? 1 : 0.1;
    const d = { arrowleft: [-step, 0], arrowright: [step, 0], arrowup: [0, step], arrowdown: [0, -step] }[key];
    if (!d) return;
    event.preventDefault();
    const [x, y] = sr[sr.moving];
    move(sr.moving, [x + d[0], y + d[1]]);
  });
  canvas.addEventListener("keyup", (event) => { if (event.key.startsWith("Arrow")) remember(); });
  canvas.addEventListener("focus", redraw);
  canvas.addEventListener("blur", redraw);
  for (const which of ["target", "obstacle"]) {
    for (const [k, axis] of [[0, "x"], [1, "y"]]) {
      $(`sr-${which}-${axis}`).addEventListener("change", (event) => {
        const x = Number(event.target.value);
        if (event.target.value.trim() === "" || !Number.isFinite(x)) { syncFields(); return; }
        const point = [...sr[which]]; point[k] = x;
        sr.moving = which; move(which, point); remember();
      });
    }
  }
  document.querySelectorAll("input[name=sr-move]").forEach((el) => el.addEventListener("change", () => select(el.value)));
  document.querySelectorAll("input[name=sr-mode], #sr-steps, #sr-model, #sr-budget-sims, #sr-budget-seconds")
    .forEach((el) => el.addEventListener("change", () => { studio.saveURL(); send(); }));
  const examples = $("sr-example");
  EXAMPLES.forEach(([name], i) => examples.add(new Option(name, String(i))));
  examples.addEventListener("change", () => {
    if (examples.value === "") return;
    const [, target, obstacle] = EXAMPLES[Number(examples.value)];
    sr.target = clampPoint(target); sr.obstacle = clampPoint(obstacle); examples.value = "";
    changed(); remember();
  });
  draw.exportButtons("sr", canvas, render);
  $("sr-design").addEventListener("click", () => {
    const a = sr.last, keep = ["model", "mode", "design", "success", "clear", "clearance", "tip_distance", "tip_tolerance", "obstacle_radius", "verification"];
    const out = { target: sr.lastRequest.target, obstacle: sr.lastRequest.obstacle, ...Object.fromEntries(keep.map((k) => [k, a[k]])) };
    draw.save("soft-robot-design.json", new Blob([`${JSON.stringify(out, null, 1)}\n`], { type: "application/json" }));
  });

  // ---- the state in the URL -------------------------------------------------------------------------------
  studio.tabs["soft-robot"] = {
    save(params) {
      params.set("target", sr.target.join(",")); params.set("obstacle", sr.obstacle.join(","));
      params.set("mode", mode()); params.set("model", $("sr-model").value);
      for (const [key, id] of [["steps", "sr-steps"], ["sims", "sr-budget-sims"], ["secs", "sr-budget-seconds"]]) params.set(key, $(id).value);
    },
    load(params) {
      const target = studio.numbers(params.get("target"), 2), obstacle = studio.numbers(params.get("obstacle"), 2);
      if (target) sr.target = clampPoint(target);
      if (obstacle) sr.obstacle = clampPoint(obstacle);
      const m = document.querySelector(`input[name=sr-mode][value="${CSS.escape(params.get("mode") || "")}"]`);
      if (m) m.checked = true;
      if ([...$("sr-model").options].some((o) => o.value === params.get("model"))) $("sr-model").value = params.get("model");
      for (const [key, id] of [["steps", "sr-steps"], ["sims", "sr-budget-sims"], ["secs", "sr-budget-seconds"]]) if (params.get(key)) $(id).value = params.get(key);
      syncFields();
    },
    async start() {
      redraw();
      try {
        sr.mesh = await studio.api("/api/soft-robot/mesh");
        area = sr.mesh.area; makeView();
        for (const which of ["target", "obstacle"]) {
          sr[which] = clampPoint(sr[which]);
          for (const [k, axis] of [[0, "x"], [1, "y"]]) Object.assign($(`sr-${which}-${axis}`), { min: area[0][k], max: area[1][k] });
        }
      } catch (e) { studio.show("sr-error", e.message); }
      syncFields(); remember(); studio.saveURL();
      await send();
    },
    shown: redraw,
  };
})();
