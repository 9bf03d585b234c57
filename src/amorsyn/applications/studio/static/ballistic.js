// amorsyn studio, ballistic tab: both launch angles that reach a distance, drawn as their flights.
"use strict";

(() => {
  const bl = studio.ballistic, c = draw.colors;
  const canvas = document.getElementById("bal-canvas");
  const $ = (id) => document.getElementById(id);
  bl.view = draw.view(canvas.width, canvas.height, [-0.3, 11, -0.3, 5.7]);

  function render(p) {
    const v = bl.view;
    draw.axes(p, v, { xlabel: "distance (m)", ylabel: "height (m)", step: 1 });
    draw.polyline(p, v, [[-0.3, 0], [11, 0]], { color: c.muted, width: 1 });
    const a = bl.last;
    if (!a) return;
    draw.polyline(p, v, a.trajectories[0], { color: c.blue, width: 2.5 });
    draw.polyline(p, v, a.trajectories[1], { color: c.red, width: 2.5, dash: [7, 4] });
    p.circle(v.px(a.distance), v.py(0), 5, { fill: c.ink });
    p.text(v.px(a.distance), v.py(0) - 10, `${a.distance.toFixed(2)} m`, { align: "center", size: 12 });
  }
  const redraw = () => render(draw.canvasPainter(canvas));

  async function update() {
    const distance = Number($("bal-distance").value);
    $("bal-distance-value").textContent = `${distance.toFixed(2)} m`;
    studio.saveURL();
    if (bl.inFlight) { bl.pending = true; return; }
    bl.inFlight = true; bl.pending = false;
    try {
      const a = await studio.api("/api/ballistic", { distance });
      bl.last = a;
      studio.show("bal-low", `${studio.fmt(a.angles_deg[0], 2)} deg`, a.angles[0]);
      studio.show("bal-high", `${studio.fmt(a.angles_deg[1], 2)} deg`, a.angles[1]);
      studio.show("bal-landing", `${studio.fmt(a.landing[0], 3)} m, ${studio.fmt(a.landing[1], 3)} m`);
      studio.show("bal-summary", `At ${distance.toFixed(2)} m: launch at ${studio.fmt(a.angles_deg[0], 1)} or ${studio.fmt(a.angles_deg[1], 1)} degrees.`);
      studio.show("bal-error", "");
      canvas.setAttribute("aria-label", `Both flights of the ball to ${distance.toFixed(2)} m: ${studio.fmt(a.angles_deg[0], 1)} and ${studio.fmt(a.angles_deg[1], 1)} degrees`);
    } catch (e) {
      studio.show("bal-error", e.message);
    } finally {
      bl.inFlight = false;
      redraw();
      if (bl.pending) update();
    }
  }
  $("bal-distance").addEventListener("input", update);
  draw.exportButtons("bal", canvas, render);

  studio.tabs.ballistic = {
    save(params) { params.set("distance", $("bal-distance").value); },
    load(params) {
      const d = Number(params.get("distance"));
      if (params.get("distance") && Number.isFinite(d)) $("bal-distance").value = String(draw.clamp(d, 0.2, 10.19));
    },
    async start() { redraw(); await update(); },
    shown: redraw,
  };
})();
