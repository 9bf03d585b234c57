// amorsyn studio: the page's common parts, plain JavaScript talking to the JSON API under the page:
// requests and their errors in plain words, the server's status, the tabs, the state in the URL.
"use strict";

const studio = { soft: { requests: 0, answers: 0 }, fiber: { requests: 0, answers: 0 }, ballistic: {}, online: null, tabs: {} };
window.studio = studio;

// The words a person would use for the fields the server names in its messages.
const FIELD_WORDS = {
  budget_sims: "the budget of true simulations", budget_seconds: "the budget of seconds",
  refine_steps: "the number of BFGS steps", target: "the target", obstacle: "the obstacle",
  distance: "the distance", points: "the drawn curve", units: "the units", material: "the material",
  printer: "the printer", model: "the model", file: "the uploaded file",
};
const HINTS = {
  400: "Reload the page and try again.",
  403: "Open the studio at the address amorsyn serve printed.",
  404: "Reload the page and try again.",
  413: "Use fewer points or a smaller file.",
  415: "Choose a .csv or .svg file.",
  422: "Change it and try again.",
};

studio.plain = function (message, status) {
  let text = String(message).replace(/field '(\w+)'/g, (_, name) => FIELD_WORDS[name] || name);
  text = text.charAt(0).toUpperCase() + text.slice(1);
  if (!/[.!?]$/.test(text)) text += ".";
  const hint = status >= 500 ? "This is a defect of the studio; the server's log has the details." : HINTS[status];
  return hint ? `${text} ${hint}` : text;
};

const STOPPED = "The studio's server has stopped: start amorsyn serve again, then reload this page.";

studio.api = async function (path, body) {
  const options = body === undefined ? {} : {
    method: "POST", headers: { "Content-Type": "application/json" }, body: JSON.stringify(body),
  };
  let response;
  try {
    response = await fetch(path, options);
  } catch (e) {
    studio.setOnline(false);
    throw new Error(STOPPED);
  }
  let data = {};
  try { data = await response.json(); } catch (e) { /* a body that is not JSON: the status says enough */ }
  if (!response.ok) throw new Error(studio.plain(data.error || `the server answered HTTP ${response.status}`, response.status));
  return data;
};

// A number typed into the page, checked here with a message in plain words before any request.
studio.numberInput = function (id, what, lo, hi, integer = false) {
  const el = document.getElementById(id), x = Number(el.value);
  const ok = el.value.trim() !== "" && Number.isFinite(x) && x >= lo && x <= hi && (!integer || Number.isInteger(x));
  el.setAttribute("aria-invalid", String(!ok));
  if (!ok) throw new Error(`Enter ${integer ? "a whole number" : "a number"} of ${what} from ${lo} to ${hi}.`);
  return x;
};

studio.fmt = (x, digits = 4) => (x === null || x === undefined ? "-" : Number(x).toFixed(digits));
studio.ms = (seconds) => (seconds === null || seconds === undefined ? "-" : `${(1000 * seconds).toFixed(1)} ms`);
studio.show = function (id, text, value) {
  const el = document.getElementById(id);
  el.textContent = text;
  if (value !== undefined) el.dataset.value = value === null ? "" : String(value);
};

// A tab's results and the input they belong to: current, pending (a request on its way), stale
// (the input changed or its request failed: the numbers shown are for the previous input).
const STATE_WORDS = {
  empty: "", current: "",
  pending: "Computing the answer for the new input...",
  stale: "Out of date: the numbers and drawing are for the previous input.",
  error: "No answer for this input: the numbers and drawing are for the previous input.",
};
studio.mark = function (prefix, state) {
  const box = document.getElementById(`${prefix}-results`);
  box.dataset.state = state;
  box.setAttribute("aria-busy", String(state === "pending"));
  const had = box.dataset.answered === "yes";
  studio.show(`${prefix}-state`, state === "error" && !had ? "" : STATE_WORDS[state]);
  if (state === "current") box.dataset.answered = "yes";
};

// ---- server status ------------------------------------------------------------------------------
studio.setOnline = function (online) {
  if (online === studio.online) return;
  studio.online = online;
  document.body.classList.toggle("offline", !online);
  if (!online) {
    const el = document.getElementById("status");
    el.dataset.state = "offline"; el.textContent = STOPPED;
  }
};

async function pollStatus() {
  let s;
  try {
    const response = await fetch("/api/status");
    s = await response.json();
  } catch (e) {
    studio.setOnline(false);
    setTimeout(pollStatus, 2000);
    return;
  }
  const el = document.getElementById("status");
  const state = s.ready ? "ready" : "loading";
  if (el.dataset.state !== state || studio.online === false) {
    el.dataset.state = state;
    el.textContent = s.ready ? "Ready: the models are loaded." : "Loading the models: the first answers take a few seconds...";
  }
  studio.setOnline(true);
  setTimeout(pollStatus, s.ready ? 2000 : 500);
}

// ---- tabs (WAI-ARIA tabs: arrow keys, Home and End move between them) -------------------------------
const tabButtons = [...document.querySelectorAll("[role=tab]")];
studio.selectTab = function (name, focus = false) {
  for (const b of tabButtons) {
    const on = b.dataset.tab === name;
    b.setAttribute("aria-selected", String(on));
    b.tabIndex = on ? 0 : -1;
    document.getElementById(b.getAttribute("aria-controls")).hidden = !on;
    if (on && focus) b.focus();
  }
  studio.tab = name;
  studio.saveURL();
  const tab = studio.tabs[name];
  if (tab && tab.shown) tab.shown();
};
tabButtons.forEach((button, i) => {
  button.addEventListener("click", () => studio.selectTab(button.dataset.tab));
  button.addEventListener("keydown", (event) => {
    const n = tabButtons.length;
    const to = { ArrowRight: (i + 1) % n, ArrowLeft: (i + n - 1) % n, Home: 0, End: n - 1 }[event.key];
    if (to === undefined) return;
    event.preventDefault();
    studio.selectTab(tabButtons[to].dataset.tab, true);
  });
});

// ---- the state in the URL (a reload or a shared link opens the same view) --------------------------
studio.loading = true;
studio.saveURL = function () {
  if (studio.loading) return;
  const params = new URLSearchParams();
  params.set("tab", studio.tab || "soft-robot");
  for (const tab of Object.values(studio.tabs)) tab.save(params);
  history.replaceState(null, "", `#${params.toString().replace(/%2C/g, ",").replace(/%7E/g, "~")}`);
};
studio.urlParams = () => new URLSearchParams(location.hash.slice(1));
studio.numbers = function (text, n) {
  if (!text) return null;
  const xs = text.split(",").map(Number);
  return xs.length === n && xs.every(Number.isFinite) ? xs : null;
};

// Every tab's script registers {save, load, start, shown}; this starts them once all are loaded.
document.addEventListener("DOMContentLoaded", async () => {
  const params = studio.urlParams();
  for (const tab of Object.values(studio.tabs)) tab.load(params);
  const first = params.get("tab");
  studio.loading = false;
  studio.selectTab(studio.tabs[first] ? first : "soft-robot");
  pollStatus();
  await Promise.all(Object.values(studio.tabs).map((tab) => tab.start()));
});
