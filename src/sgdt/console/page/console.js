"use strict";
// The console's page: one WebSocket for the episode (JSON messages and binary frames), fetch
// for the operator's requests. The token comes from the address (?token=...), as printed.
const token = new URLSearchParams(location.search).get("token") || "";
const $ = (id) => document.getElementById(id);
// what the page saw, for the browser tests and benchmarks/bench_console.py
const probe = window.__sgdt = {frames: 0, latencies: [], step: -1, states: [], messages: 0,
                               stateTimes: []};
let episode = null, drawn = -1;  // the episode shown, and the step of the frame drawn last
let config = {}, timelineCount = 0, rateShown = 0, pendingId = null, socket = null, frameTimes = [];

function show(message) {
  const box = $("error");
  box.textContent = message || "";
  box.hidden = !message;
}

async function api(path, body) {
  const response = await fetch(path, {
    method: body === undefined ? "GET" : "POST",
    headers: {"X-Sgdt-Token": token, "Content-Type": "application/json"},
    body: body === undefined ? undefined : JSON.stringify(body)});
  let data = {};
  try { data = await response.json(); } catch (e) { data = {}; }
  if (!response.ok) {
    throw new Error(data.error || `${response.status} ${response.statusText}`);
  }
  return data;
}

function setState(state) {
  const pill = $("state");
  pill.textContent = state;
  pill.className = "pill " + state;
  if (probe.states.length < 10000) {
    probe.states.push(state);
    probe.stateTimes.push([state, performance.now()]);
  }
}

function renderPlan(plan) {
  const list = $("plan");
  list.replaceChildren(...plan.map((entry) => {
    const item = document.createElement("li");
    item.textContent = entry.subgoal;
    item.className = entry.status;
    item.dataset.status = entry.status;
    return item;
  }));
}

function describe(e) {
  const at = e.step !== undefined ? `step ${e.step}: ` : "";
  switch (e.kind) {
    case "planning":
      return `draft ${e.attempt}: ${e.valid ? "valid" : "invalid: " + e.reason}`;
    case "plan":
      return `plan of ${e.steps} subgoals from ${e.source} after ${e.replans} replan(s), ` +
             `${e.seconds.toFixed(1)} s`;
    case "monitor-replan": {
      const seen = [...(e.added || []).map((f) => "+" + f),
                    ...(e.removed || []).map((f) => "-" + f)];
      return `${at}replan (${e.trigger}${seen.length ? ": " + seen.join(", ") : ""}): ` +
             (e.stopped ? `stopped: ${e.stopped}` :
              `${e.plan.length} subgoals from ${e.source}, ${e.seconds.toFixed(1)} s`);
    }
    case "guidance-refused":
      return `guidance "${e.text}" refused: ${e.refused}`;
    case "monitor-reground":
      return `${at}regrounded ${e.item} (${(100 * e.offset_m).toFixed(1)} cm off)`;
    case "monitor-guidance":
      return `${at}guidance "${e.text}": ` +
             (e.refused ? `refused: ${e.refused}` : `applied: ${e.edits.join("; ")}`);
    case "guidance-confirmed":
      return `guidance confirmed: ${e.edits.join("; ")}`;
    case "guidance-cancelled":
      return `guidance cancelled: "${e.text}"`;
    case "disturbance":
      return e.skipped ? `${at}${e.disturbance} not applied: ${e.skipped}` :
             `${at}disturbance: ${e.disturbance} ${e.item || e.slot || ""}` +
             (e.by ? " (by the operator)" : "");
    case "stop":
      return `${at}stopped by the operator`;
    default:
      return `${at}${e.kind}`;
  }
}

function addTimeline(entry) {
  if (entry.n !== undefined && entry.n < timelineCount) return;  // in the snapshot already
  timelineCount = (entry.n !== undefined ? entry.n : timelineCount) + 1;
  const item = document.createElement("li");
  item.textContent = describe(entry);
  item.dataset.kind = entry.kind;
  if (entry.refused) item.className = "refused";
  if (entry.stopped) item.className = "stopped";
  $("timeline").append(item);
  item.scrollIntoView({block: "nearest"});
}

function renderReport(report, gif) {
  const box = $("report");
  if (!report || Object.keys(report).length === 0) {
    box.textContent = "none yet";
    box.className = "muted";
    return;
  }
  const collisions = Object.values(report.collisions || {}).reduce((a, b) => a + b, 0);
  box.className = "";
  box.replaceChildren();
  const line = document.createElement("p");
  line.dataset.testid = "report-line";
  line.textContent = `success: ${report.success ? "yes" : "no"} · placement ` +
    `${report.placement_success ? "right" : "wrong"} · collisions ${collisions} · ` +
    `${report.steps} steps · planning replans ${report.replans} · execution replans ` +
    `${report.execution_replans}` + (report.stopped ? ` · stopped: ${report.stopped}` : "") +
    ((report.placement_faults || []).length ? ` · ${report.placement_faults.join("; ")}` : "");
  box.append(line);
  if (gif) {
    const link = document.createElement("a");
    link.href = `/api/episode.gif?token=${encodeURIComponent(token)}`;
    link.textContent = "download the episode's GIF";
    link.dataset.testid = "gif";
    box.append(link);
  }
}

function applySnapshot(s) {
  episode = s.episode === undefined ? null : s.episode;
  drawn = -1;
  timelineCount = 0;
  $("timeline").replaceChildren();
  setState(s.state);
  renderPlan(s.plan || []);
  (s.timeline || []).forEach(addTimeline);
  renderReport(s.report, s.gif);
  show(s.error);
  $("arms").textContent = s.robots && s.robots.length ? `arms: ${s.robots.join(" · ")}` : "";
  config = s.config || {};
  showRecipe(s.state === "idle" ? null : s.recipe);
}

function showRecipe(recipe) {
  const c = config;
  $("caption").textContent = recipe === null ? "no episode yet" :
    `${c.task}${c.task === "sandwich" ? " of " + c.items : ""}, seed ${c.seed}` +
    (recipe && recipe.length ? `: ${recipe.join(" → ")}` : "");
}

function onMessage(m) {
  probe.messages += 1;
  if (m.type !== "snapshot" && m.episode !== episode) return;  // an episode no longer shown
  switch (m.type) {
    case "snapshot": applySnapshot(m); break;
    case "state": setState(m.state); if (m.error) show(m.error); break;
    case "plan": renderPlan(m.plan); break;
    case "timeline": addTimeline(m.entry); break;
    case "report": renderReport(m.report, m.gif); break;
    case "recipe": showRecipe(m.recipe); break;
  }
}

function onFrame(buffer) {
  // decoded off the page's thread, drawn onto a canvas: no layout, no image element churn
  const view = new DataView(buffer);
  const rendered = view.getFloat64(0, true), step = view.getUint32(8, true);
  createImageBitmap(new Blob([buffer.slice(12)], {type: "image/jpeg"})).then((bitmap) => {
    if (step >= drawn) {  // decoded out of order: an older frame is not drawn over a newer
      drawn = step;
      $("view").getContext("2d").drawImage(bitmap, 0, 0);
      if (probe.latencies.length < 100000) probe.latencies.push(Date.now() / 1000 - rendered);
    }
    bitmap.close();
  }).catch(() => {});
  probe.frames += 1;
  probe.step = step;
  const now = performance.now();
  frameTimes.push(now);
  while (frameTimes.length && now - frameTimes[0] > 2000) frameTimes.shift();
  if (now - rateShown > 500) {  // the counter's text, twice a second
    rateShown = now;
    $("rate").textContent = `step ${step} · ${(frameTimes.length / 2).toFixed(0)} frames/s`;
  }
}

function connect() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  socket = new WebSocket(`${scheme}://${location.host}/api/stream?token=` +
                         encodeURIComponent(token));
  socket.binaryType = "arraybuffer";
  socket.onmessage = (event) => {
    if (typeof event.data === "string") onMessage(JSON.parse(event.data));
    else onFrame(event.data);
  };
  socket.onclose = () => { setState("disconnected"); setTimeout(connect, 1000); };
}

async function act(path, body) {
  try { show(""); return await api(path, body); } catch (e) { show(e.message); return null; }
}

function numberOf(id, name) {
  const text = $(id).value.trim();
  if (text === "" || !Number.isFinite(Number(text))) throw new Error(`${name} must be a number`);
  return Number(text);
}

$("start").addEventListener("submit", (event) => {
  event.preventDefault();
  let form;
  try {
    form = {task: $("task").value, items: Number($("items").value),
            seed: numberOf("seed", "seed"), planner: $("planner").value,
            pace: numberOf("pace", "pace"), checkpoint: $("checkpoint").value.trim()};
  } catch (e) { show(e.message); return; }
  act("/api/episodes", form);
});
for (const action of ["pause", "resume", "stop"]) {
  $(action).addEventListener("click", () => act("/api/control", {action}));
}
for (const button of document.querySelectorAll(".disturb")) {
  button.addEventListener("click", () => act("/api/disturb", {kind: button.dataset.kind}));
}
$("guidance").addEventListener("submit", async (event) => {
  event.preventDefault();
  const text = $("words").value.trim();
  if (!text) return;
  const box = $("compiled"), yes = $("confirm"), no = $("cancel");
  pendingId = null;  // a sentence not yet answered is dropped: Confirm is for this one
  yes.hidden = true; no.hidden = true;
  box.dataset.state = "compiling";
  $("compiled-text").textContent = "compiling ...";
  box.className = "";
  box.hidden = false;
  const answer = await act("/api/guidance", {text});
  if (!answer) { box.hidden = true; return; }
  if (answer.refused) {
    pendingId = null;
    box.className = "refused";
    box.dataset.state = "refused";
    $("compiled-text").textContent = `refused: ${answer.refused}`;
    yes.hidden = true; no.hidden = true;
    return;
  }
  pendingId = answer.id;
  box.dataset.state = "compiled";
  $("compiled-text").textContent = answer.summary;
  yes.hidden = false; no.hidden = false;
});
async function answer(confirm) {
  if (pendingId === null) return;
  const ident = pendingId;
  pendingId = null;
  $("compiled").hidden = true;
  await act(`/api/guidance/${ident}`, {confirm});
  if (confirm) $("words").value = "";
}
$("confirm").addEventListener("click", () => answer(true));
$("cancel").addEventListener("click", () => answer(false));
$("link").textContent = "";
connect();
