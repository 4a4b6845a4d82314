// pzdrig operator page: token, rig status, start a template sequence, live progress (SSE via fetch).
"use strict";
const API = "/api/v1";
let token = localStorage.getItem("pzdrig-token") || "";
let currentRun = null;
let streamAbort = null;
const $ = (id) => document.getElementById(id);

function headers(json) {
  const h = { "Authorization": "Bearer " + token };
  if (json) h["Content-Type"] = "application/json";
  return h;
}

async function api(method, path, body) {
  const response = await fetch(API + path, { method, headers: headers(body !== undefined),
    body: body === undefined ? undefined : JSON.stringify(body) });
  const text = await response.text();
  let data = null;
  try { data = text ? JSON.parse(text) : null; } catch (e) { data = text; }
  if (response.status === 401 && token) {
    // a refused token is forgotten at once: polling with it would count as failed sign-ins and get this
    // computer rate-limited (429) for every token
    token = "";
    localStorage.removeItem("pzdrig-token");
    $("whoami").textContent = "token refused: enter a valid one";
  }
  if (!response.ok) {
    const detail = data && data.detail !== undefined ? data.detail : data;
    const message = Array.isArray(detail) ? detail.map((d) => d.message || JSON.stringify(d)).join("; ")
      : (typeof detail === "string" ? detail : JSON.stringify(detail));
    throw new Error(response.status + " " + message);
  }
  return data;
}

function logEvent(text) {
  const li = document.createElement("li");
  li.textContent = new Date().toLocaleTimeString() + " " + text;
  const log = $("event-log");
  log.prepend(li);
  while (log.children.length > 50) log.removeChild(log.lastChild);
}

function showRun(view) {
  if (!view) return;
  $("run-id").textContent = view.id;
  $("run-state").textContent = view.state;
  $("run-step").textContent = view.step === null || view.step === undefined ? "—" : (view.step + 1) + " / " + view.steps_total;
  setProgress(view.progress || 0);
}

function setProgress(fraction) {
  $("run-progress").value = fraction;
  $("run-progress-text").textContent = (100 * fraction).toFixed(1) + " %";
}

async function refreshStatus() {
  if (!token) return;
  try {
    const s = await api("GET", "/rig/status");
    const rows = [["rig state", s.rig.state], ["measured voltage (V)", s.measured_voltage_v],
      ["damper temperature (°C)", s.rig.damper_temperature_c], ["supply pressure (Pa)", s.rig.supply_pressure_pa],
      ["e-stop latched", s.estop_latched + (s.estop_reason ? " — " + s.estop_reason : "")],
      ["active run", s.active_run_id || "—"], ["simulated", s.simulated],
      ["recent faults", s.faults.map((f) => f.code).join(", ") || "none"]];
    $("rig-status").innerHTML = "";
    for (const [k, v] of rows) {
      const tr = document.createElement("tr");
      tr.innerHTML = "<td></td><td></td>";
      tr.children[0].textContent = k;
      tr.children[1].textContent = typeof v === "number" ? v.toFixed(2) : String(v);
      $("rig-status").appendChild(tr);
    }
    if (currentRun) showRun(await api("GET", "/runs/" + currentRun));
  } catch (e) { $("rig-status").innerHTML = "<tr><td class='error'></td></tr>"; $("rig-status").firstChild.firstChild.textContent = e.message; }
}

async function refreshRuns() {
  if (!token) return;
  try {
    const runs = await api("GET", "/runs?limit=20");
    const body = $("runs");
    body.innerHTML = "";
    for (const run of runs) {
      const tr = document.createElement("tr");
      tr.innerHTML = "<td class='mono'></td><td></td><td></td><td></td><td></td>";
      tr.children[0].textContent = run.id;
      tr.children[1].textContent = run.name;
      tr.children[2].textContent = run.state;
      tr.children[3].textContent = (100 * (run.progress || 0)).toFixed(0) + " %";
      for (const ext of ["csv", "parquet", "mf4"]) {
        const a = document.createElement("a");
        a.textContent = ext; a.href = "#"; a.style.marginRight = "0.5em";
        a.onclick = (ev) => { ev.preventDefault(); download(run.id, ext); };
        tr.children[4].appendChild(a);
      }
      body.appendChild(tr);
    }
  } catch (e) { /* status shows the error */ }
}

async function download(runId, ext) {
  const response = await fetch(API + "/runs/" + runId + "/data." + ext, { headers: headers(false) });
  const blob = await response.blob();
  const a = document.createElement("a");
  a.href = URL.createObjectURL(blob); a.download = runId + "." + ext; a.click();
}

async function follow(runId) {
  if (streamAbort) streamAbort.abort();
  streamAbort = new AbortController();
  const response = await fetch(API + "/runs/" + runId + "/events", { headers: headers(false), signal: streamAbort.signal });
  const reader = response.body.getReader();
  const decoder = new TextDecoder();
  let buffer = "";
  for (;;) {
    const { value, done } = await reader.read();
    if (done) break;
    buffer += decoder.decode(value, { stream: true });
    let cut;
    while ((cut = buffer.indexOf("\n\n")) >= 0) {
      const block = buffer.slice(0, cut); buffer = buffer.slice(cut + 2);
      let event = "message", data = "";
      for (const line of block.split("\n")) {
        if (line.startsWith("event: ")) event = line.slice(7);
        else if (line.startsWith("data: ")) data += line.slice(6);
      }
      if (data) handleEvent(event, JSON.parse(data));
    }
  }
}

function handleEvent(event, data) {
  if (event === "state") {
    $("run-state").textContent = data.state;
    logEvent("state " + data.state + (data.reason ? " (" + data.reason + ")" : ""));
    refreshRuns();
  } else if (event === "progress") {
    setProgress(data.progress);
    $("run-step").textContent = (data.step + 1) + " / " + data.steps_total;
  } else if (event === "sample") {
    $("live-sample").textContent = "x = " + (data.displacement_m * 1e3).toFixed(2) + " mm, v = " +
      (data.velocity_m_s * 1e3).toFixed(1) + " mm/s, F = " + data.force_n.toFixed(0) + " N, U = " +
      (data.voltage_v === null ? "—" : data.voltage_v.toFixed(1)) + " V";
  } else if (event === "fault" || event === "estop") {
    logEvent(event + " " + (data.code || "") + " " + (data.reason || ""));
  } else if (event === "document.step") {
    logEvent("step " + data.index + " recorded: " + data.samples + " samples at " + data.voltage_v + " V");
  }
}

async function action(name) {
  if (!currentRun) return;
  try { showRun(await api("POST", "/runs/" + currentRun + "/" + name)); logEvent(name + " requested"); }
  catch (e) { logEvent(name + " failed: " + e.message); }
}

$("token-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  token = $("token").value.trim();
  localStorage.setItem("pzdrig-token", token);
  try { await api("GET", "/rig/status"); $("whoami").textContent = "token accepted"; }
  catch (e) { $("whoami").textContent = e.message; }
  refreshStatus(); refreshRuns();
});

$("start-form").addEventListener("submit", async (ev) => {
  ev.preventDefault();
  $("start-result").className = "message";
  try {
    const params = JSON.parse($("template-params").value || "{}");
    if ($("damper-id").value) params.damper_id = $("damper-id").value;
    const sequence = await api("POST", "/sequences/templates/" + $("template").value, params);
    const accepted = await api("POST", "/runs", { sequence });
    currentRun = accepted.id;
    $("start-result").textContent = "run " + accepted.id + " " + accepted.state;
    $("run-id").textContent = accepted.id;
    $("run-state").textContent = accepted.state;
    follow(accepted.id).catch((e) => logEvent("event stream closed: " + e.message));
    refreshRuns();
  } catch (e) { $("start-result").className = "message error"; $("start-result").textContent = e.message; }
});

$("pause").onclick = () => action("pause");
$("hold").onclick = () => action("hold");
$("resume").onclick = () => action("resume");
$("abort").onclick = () => action("abort");
$("rig-reset").onclick = async () => { try { await api("POST", "/rig/reset"); refreshStatus(); } catch (e) { logEvent(e.message); } };
$("estop").onclick = async () => {
  try { await api("POST", "/rig/estop", { reason: "operator page e-stop button" }); logEvent("E-STOP sent"); }
  catch (e) { logEvent("E-STOP failed: " + e.message); }
  refreshStatus();
};

$("token").value = token;
setInterval(refreshStatus, 1000);
setInterval(refreshRuns, 5000);
refreshStatus(); refreshRuns();
