// amorsyn studio: plain JavaScript on canvas, talking to the JSON API under the page.
"use strict";

const studio = { soft: { requests: 0, answers: 0 }, fiber: {}, ballistic: {} };
window.studio = studio;

async function api(path, body) {
  const options = body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  };
  const response = await fetch(path, options);
  const data = await response.json();
  if (!response.ok) throw new Error(data.error || `HTTP ${response.status}`);
  return data;
}

function fmt(x, digits = 4) { return x === null || x === undefined ? "-" : Number(x).toFixed(digits); }
function ms(seconds) { return seconds === null || seconds === undefined ? "-" : `${(1000 * seconds).toFixed(1)} ms`; }
function show(id, text, value) {
  const el = document.getElementById(id);
  el.textContent = text;
  if (value !== undefined) el.dataset.value = value === null ? "" : String(value);
}

// A view maps world (x, y up) to canvas pixels.
function view(canvas, x0, x1, y0, y1) {
  const s = Math.min(canvas.width / (x1 - x0), canvas.height / (y1 - y0));
  return {
    s, px: (x) => (x - x0) * s, py: (y) => canvas.height - (y - y0) * s,
    wx: (px) => px / s + x0, wy: (py) => (canvas.height - py) / s + y0,
  };
}

function polyline(ctx, v, points, color, width = 2, dash = []) {
  if (!points || points.length < 2) return;
  ctx.save(); ctx.strokeStyle = color; ctx.lineWidth = width; ctx.setLineDash(dash); ctx.beginPath();
  points.forEach(([x, y], i) => (i ? ctx.lineTo(v.px(x), v.py(y)) : ctx.moveTo(v.px(x), v.py(y))));
  ctx.stroke(); ctx.restore();
}

function canvasPoint(canvas, event) {
  const r = canvas.getBoundingClientRect();
  return [(event.clientX - r.left) * canvas.width / r.width, (event.clientY - r.top) * canvas.height / r.height];
}

// ---- tabs ---------------------------------------------------------------------------------------
document.querySelectorAll("nav .tab").forEach((button) => button.addEventListener("click", () => {
  document.querySelectorAll("nav .tab").forEach((b) => b.setAttribute("aria-selected", String(b === button)));
  document.querySelectorAll(".panel").forEach((p) => { p.hidden = p.id !== `tab-${button.dataset.tab}`; });
}));

async function pollStatus() {
  try {
    const s = await api("/api/status");
    show("status", s.ready ? `models loaded: ${s.models.join(", ")}` : "loading models...");
    if (!s.ready) setTimeout(pollStatus, 500);
  } catch (e) { show("status", `server unreachable: ${e.message}`); }
}

// ---- soft robot ---------------------------------------------------------------------------------
const sr = studio.soft;
const srCanvas = document.getElementById("sr-canvas");
const srView = view(srCanvas, -10.5, 11, -5, 11);
sr.target = [3.0, 8.0];
sr.obstacle = [-0.53, 4.43];

function drawMesh(ctx, vertices, triangles, color, width) {
  ctx.save(); ctx.strokeStyle = color; ctx.lineWidth = width; ctx.beginPath();
  for (const [a, b, c] of triangles) {
    ctx.moveTo(srView.px(vertices[a][0]), srView.py(vertices[a][1]));
    ctx.lineTo(srView.px(vertices[b][0]), srView.py(vertices[b][1]));
    ctx.lineTo(srView.px(vertices[c][0]), srView.py(vertices[c][1]));
    ctx.closePath();
  }
  ctx.stroke(); ctx.restore();
}

function drawSoftRobot() {
  const ctx = srCanvas.getContext("2d");
  ctx.clearRect(0, 0, srCanvas.width, srCanvas.height);
  const last = sr.last;
  const radius = last ? last.obstacle_radius : 0.9;
  ctx.fillStyle = last && !last.success ? "rgba(214,39,40,0.45)" : "rgba(120,120,120,0.45)";
  ctx.beginPath();
  ctx.arc(srView.px(sr.obstacle[0]), srView.py(sr.obstacle[1]), radius * srView.s, 0, 2 * Math.PI);
  ctx.fill();
  if (sr.mesh) drawMesh(ctx, sr.mesh.rest, sr.mesh.triangles, "#bbb", 0.7);
  if (sr.mesh && last && last.realization) {
    drawMesh(ctx, last.realization, sr.mesh.triangles, "#1f77b4", 0.8);
    const tip = last.realization[sr.mesh.tip];
    ctx.fillStyle = "#e69500"; ctx.beginPath();
    ctx.arc(srView.px(tip[0]), srView.py(tip[1]), 4, 0, 2 * Math.PI); ctx.fill();
  }
  const [tx, ty] = [srView.px(sr.target[0]), srView.py(sr.target[1])];
  ctx.strokeStyle = "#000"; ctx.lineWidth = 3; ctx.beginPath();
  ctx.moveTo(tx - 8, ty - 8); ctx.lineTo(tx + 8, ty + 8); ctx.moveTo(tx - 8, ty + 8); ctx.lineTo(tx + 8, ty - 8);
  ctx.stroke();
}

function softRobotRequest() {
  const mode = document.querySelector("input[name=sr-mode]:checked").value;
  const body = { target: sr.target, obstacle: sr.obstacle, mode, model: document.getElementById("sr-model").value };
  if (mode === "refine") body.refine_steps = Number(document.getElementById("sr-steps").value);
  if (mode === "verify") {
    body.budget_sims = Number(document.getElementById("sr-budget-sims").value);
    body.budget_seconds = Number(document.getElementById("sr-budget-seconds").value);
  }
  return body;
}

// One request in flight; moves made meanwhile are coalesced into the next one.
async function updateSoftRobot() {
  if (sr.inFlight) { sr.pending = true; return; }
  sr.inFlight = true; sr.pending = false; sr.requests += 1;
  const body = softRobotRequest();
  const t0 = performance.now();
  try {
    const answer = await api("/api/soft-robot", body);
    sr.last = answer; sr.lastRequest = body; sr.answers += 1;
    const roundTrip = (performance.now() - t0) / 1000;
    show("sr-success", answer.success ? "yes" : "no", answer.success);
    document.getElementById("sr-success").className = answer.success ? "ok" : "bad";
    show("sr-clearance", fmt(answer.clearance), answer.clearance);
    show("sr-tip", fmt(answer.tip_distance), answer.tip_distance);
    const v = answer.verification || null;
    show("sr-verdict", v ? v.verdict + (v.stopped ? ` (${v.stopped})` : "") : "-", v ? v.verdict : null);
    document.getElementById("sr-verdict").className = v ? (v.verdict === "passed" ? "ok" : "bad") : "";
    show("sr-rung", v ? v.rung : "-", v ? v.rung : null);
    show("sr-sims", v ? `${v.simulations} of ${v.budget.simulations}` : "-", v ? v.simulations : null);
    show("sr-cost", v && v.true_cost !== null ? fmt(v.true_cost, 5) : "-", v ? v.true_cost : null);
    show("sr-time-verify", v ? ms(v.seconds) : "-", v ? v.seconds : null);
    show("sr-time-synthesize", ms(answer.seconds.synthesize));
    show("sr-time-simulate", ms(answer.seconds.simulate));
    show("sr-time-roundtrip", ms(roundTrip), roundTrip);
    show("sr-error", "");
  } catch (e) {
    show("sr-error", e.message);
  } finally {
    sr.inFlight = false;
    drawSoftRobot();
    if (sr.pending) updateSoftRobot();
  }
}

srCanvas.addEventListener("pointerdown", (event) => {
  const [px, py] = canvasPoint(srCanvas, event);
  const [x, y] = [srView.wx(px), srView.wy(py)];
  const dTarget = Math.hypot(x - sr.target[0], y - sr.target[1]);
  const dObstacle = Math.hypot(x - sr.obstacle[0], y - sr.obstacle[1]);
  sr.dragging = dTarget < 0.7 ? "target" : dObstacle < 0.9 ? "obstacle" : null;
  if (sr.dragging) srCanvas.setPointerCapture(event.pointerId);
});
srCanvas.addEventListener("pointermove", (event) => {
  if (!sr.dragging) return;
  const [px, py] = canvasPoint(srCanvas, event);
  sr[sr.dragging] = [srView.wx(px), srView.wy(py)];
  drawSoftRobot();
  updateSoftRobot();
});
srCanvas.addEventListener("pointerup", () => { sr.dragging = null; });
document.querySelectorAll("input[name=sr-mode], #sr-steps, #sr-model, #sr-budget-sims, #sr-budget-seconds").forEach((el) => el.addEventListener("change", updateSoftRobot));

// ---- fiber planning -----------------------------------------------------------------------------
const fb = studio.fiber;
const fbCanvas = document.getElementById("fiber-canvas");
const drawView = view(fbCanvas, 0, 250, 0, 160); // millimetres
fb.view = drawView;

function drawFiber() {
  const ctx = fbCanvas.getContext("2d");
  ctx.clearRect(0, 0, fbCanvas.width, fbCanvas.height);
  const v = fb.view;
  if (fb.stroke) polyline(ctx, v, fb.stroke, "#444", 1.5, [6, 4]);
  const a = fb.last;
  if (!a) return;
  polyline(ctx, v, a.target, "#444", 1.5, [6, 4]);
  polyline(ctx, v, a.unplanned, "#e69500", 2);
  polyline(ctx, v, a.path, "#d62728", 1.5);
  polyline(ctx, v, a.planned, "#1f77b4", 2.5);
}

function fitView(curves) {
  const xs = curves.flat().map((p) => p[0]), ys = curves.flat().map((p) => p[1]);
  const [x0, x1, y0, y1] = [Math.min(...xs), Math.max(...xs), Math.min(...ys), Math.max(...ys)];
  const pad = 0.08 * Math.max(x1 - x0, y1 - y0, 1e-9);
  return view(fbCanvas, x0 - pad, x1 + pad, y0 - pad, y1 + pad);
}

async function planFiber(body, fit) {
  body.material = document.getElementById("fiber-material").value;
  const printer = document.getElementById("fiber-printer").value;
  if (printer) body.printer = printer; else delete body.printer;
  fb.lastBody = body; fb.lastFit = fit;
  fb.requests = (fb.requests || 0) + 1;
  const t0 = performance.now();
  try {
    const a = await api("/api/plan", body);
    fb.last = a; fb.stroke = null;
    fb.view = fit ? fitView([a.target, a.path, a.planned, a.unplanned]) : drawView;
    show("fiber-chamfer-planned", `${fmt(a.chamfer_planned, 3)} ${a.units}`, a.chamfer_planned);
    show("fiber-chamfer-unplanned", `${fmt(a.chamfer_unplanned, 3)} ${a.units}`, a.chamfer_unplanned);
    show("fiber-points", String(a.n_points));
    show("fiber-time", ms((performance.now() - t0) / 1000));
    show("fiber-error", "");
    document.getElementById("download-csv").disabled = false;
    document.getElementById("download-gcode").disabled = false;
  } catch (e) {
    show("fiber-error", e.message);
    // no download of a program planned for other settings than those on the page
    document.getElementById("download-csv").disabled = true;
    document.getElementById("download-gcode").disabled = true;
  } finally {
    drawFiber();
  }
}

fbCanvas.addEventListener("pointerdown", (event) => {
  fbCanvas.setPointerCapture(event.pointerId);
  const [px, py] = canvasPoint(fbCanvas, event);
  fb.view = drawView; fb.last = null; fb.drawing = true;
  fb.stroke = [[drawView.wx(px), drawView.wy(py)]];
  drawFiber();
});
fbCanvas.addEventListener("pointermove", (event) => {
  if (!fb.drawing) return;
  const [px, py] = canvasPoint(fbCanvas, event);
  const p = [drawView.wx(px), drawView.wy(py)];
  const q = fb.stroke[fb.stroke.length - 1];
  if (Math.hypot(p[0] - q[0], p[1] - q[1]) >= 0.5) { fb.stroke.push(p); drawFiber(); }
});
fbCanvas.addEventListener("pointerup", () => {
  if (!fb.drawing) return;
  fb.drawing = false;
  if (fb.stroke.length >= 2) planFiber({ points: fb.stroke, units: "mm" }, false);
});

document.getElementById("fiber-file").addEventListener("change", async (event) => {
  const file = event.target.files[0];
  if (!file) return;
  const text = await file.text();
  planFiber({ file: { name: file.name, text }, units: document.getElementById("fiber-units").value }, true);
});

function download(name, text) {
  const url = URL.createObjectURL(new Blob([text], { type: "text/plain" }));
  const a = document.createElement("a");
  a.href = url; a.download = name; document.body.appendChild(a); a.click(); a.remove();
  setTimeout(() => URL.revokeObjectURL(url), 1000);
}
document.getElementById("download-csv").addEventListener("click", () => download("extruder_path.csv", fb.last.csv));
document.getElementById("download-gcode").addEventListener("click", () => download(fb.last.printer ? `job-${fb.last.printer}.gcode` : "extruder_path.gcode", fb.last.gcode));
// A new material or printer plans the last target again.
document.querySelectorAll("#fiber-material, #fiber-printer").forEach((el) => el.addEventListener("change", () => {
  if (fb.lastBody) planFiber(fb.lastBody, fb.lastFit);
}));

async function loadPrinters() {
  const select = document.getElementById("fiber-printer");
  try {
    for (const p of (await api("/api/printers")).printers) {
      const option = document.createElement("option");
      option.value = p.name; option.textContent = `${p.name} (bed ${p.bed[0]} x ${p.bed[1]} ${p.units})`;
      option.title = p.description; select.appendChild(option);
    }
  } catch (e) { show("fiber-error", e.message); }
}

// ---- ballistic ----------------------------------------------------------------------------------
const bl = studio.ballistic;
const blCanvas = document.getElementById("bal-canvas");
const blView = view(blCanvas, -0.3, 11, -0.3, 5.7);

function drawBallistic() {
  const ctx = blCanvas.getContext("2d");
  ctx.clearRect(0, 0, blCanvas.width, blCanvas.height);
  polyline(ctx, blView, [[-0.3, 0], [11, 0]], "#888", 1);
  const a = bl.last;
  if (!a) return;
  polyline(ctx, blView, a.trajectories[0], "#1f77b4", 2.5);
  polyline(ctx, blView, a.trajectories[1], "#d62728", 2.5);
  ctx.fillStyle = "#000"; ctx.beginPath();
  ctx.arc(blView.px(a.distance), blView.py(0), 5, 0, 2 * Math.PI); ctx.fill();
}

async function updateBallistic() {
  const distance = Number(document.getElementById("bal-distance").value);
  document.getElementById("bal-distance-value").textContent = `${distance.toFixed(2)} m`;
  if (bl.inFlight) { bl.pending = true; return; }
  bl.inFlight = true; bl.pending = false;
  try {
    const a = await api("/api/ballistic", { distance });
    bl.last = a;
    show("bal-low", `${fmt(a.angles_deg[0], 2)} deg`, a.angles[0]);
    show("bal-high", `${fmt(a.angles_deg[1], 2)} deg`, a.angles[1]);
    show("bal-landing", `${fmt(a.landing[0], 3)} m, ${fmt(a.landing[1], 3)} m`);
    show("bal-error", "");
  } catch (e) {
    show("bal-error", e.message);
  } finally {
    bl.inFlight = false;
    drawBallistic();
    if (bl.pending) updateBallistic();
  }
}
document.getElementById("bal-distance").addEventListener("input", updateBallistic);

// ---- start --------------------------------------------------------------------------------------
(async () => {
  pollStatus();
  loadPrinters();
  drawSoftRobot(); drawFiber(); drawBallistic();
  try { sr.mesh = await api("/api/soft-robot/mesh"); } catch (e) { show("sr-error", e.message); }
  updateSoftRobot();
  updateBallistic();
})();
