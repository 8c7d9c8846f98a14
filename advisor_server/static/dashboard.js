// The live dashboard: one card per vehicle, fed by the server-sent event stream /v1/events.
"use strict";

const token = new URLSearchParams(location.search).get("token");
const withToken = (path) => (token ? `${path}${path.includes("?") ? "&" : "?"}token=${encodeURIComponent(token)}` : path);
const cards = new Map();

function card(vehicle) {
  let node = cards.get(vehicle);
  if (!node) {
    node = document.getElementById("vehicle-card").content.firstElementChild.cloneNode(true);
    node.dataset.vehicle = vehicle;
    node.querySelector(".name").textContent = vehicle;
    const img = node.querySelector("img");
    img.addEventListener("load", () => { img.dataset.loaded = "1"; });
    document.getElementById("vehicles").appendChild(node);
    cards.set(vehicle, node);
  }
  return node;
}

function drawLatency(canvas, samples) {
  const ctx = canvas.getContext("2d");
  const w = canvas.width, h = canvas.height;
  ctx.clearRect(0, 0, w, h);
  if (!samples.length) return;
  const top = Math.max(...samples.map((s) => s.total), 1);
  const step = w / Math.max(samples.length, 1);
  samples.forEach((s, i) => {
    const total = (s.total / top) * (h - 12), model = (s.model / top) * (h - 12);
    ctx.fillStyle = "#9ab8e6"; ctx.fillRect(i * step, h - total, step - 1, total);
    ctx.fillStyle = "#3566b0"; ctx.fillRect(i * step, h - model, step - 1, model);
  });
  ctx.fillStyle = "#444"; ctx.font = "10px sans-serif";
  ctx.fillText(`max ${top.toFixed(1)} ms`, 2, 10);
}

function show(view) {
  const node = card(view.vehicle);
  if (view.frame_seq !== null) {
    const img = node.querySelector("img");
    const src = withToken(`v1/vehicles/${encodeURIComponent(view.vehicle)}/frame.jpg?seq=${view.frame_seq}`);
    if (img.getAttribute("src") !== src) img.setAttribute("src", src);
    node.querySelector(".seq").textContent = `frame ${view.frame_seq}`;
  }
  const ins = view.instruction;
  if (ins) {
    const command = node.querySelector(".command");
    command.textContent = ins.command || "no command";
    command.dataset.command = ins.command || "none";
    const conf = ins.confidence === null ? "" : ` · confidence ${ins.confidence.toFixed(2)}`;
    const ms = ((ins.t_server_done_ns - ins.t_server_recv_ns) / 1e6).toFixed(1);
    node.querySelector(".details").textContent =
      `answers frame ${ins.frame_seq} · ${ins.backend}/${ins.model} · ${ms} ms${conf}`;
    node.querySelector(".reasoning").textContent = ins.reasoning || "";
  }
  drawLatency(node.querySelector("canvas"), view.latency_ms);
}

function connect() {
  const link = document.getElementById("link");
  const source = new EventSource(withToken("v1/events"));
  source.addEventListener("open", () => { link.dataset.state = "open"; link.textContent = "live"; });
  source.addEventListener("error", () => { link.dataset.state = "closed"; link.textContent = "reconnecting…"; });
  source.addEventListener("update", (event) => {
    const data = JSON.parse(event.data);
    data.vehicles.forEach(show);
    const s = data.summary;
    const replicas = s.live_advisors.length > 1 ? ` · ${s.server}, one of ${s.live_advisors.length} replicas (${s.live_advisors.join(", ")}); its cars below` : "";
    document.getElementById("backend").textContent = `${s.backend} / ${s.model} · ${s.inflight} in flight${replicas}`;
    const waiting = document.getElementById("waiting");
    waiting.hidden = document.getElementById("vehicles").children.length > 0;
    waiting.textContent = `Waiting for cars: no car has sent this advisor (${s.backend} / ${s.model}) a frame yet.`;
    const dropped = Object.entries(s.dropped).map(([k, v]) => `${k} ${v}`).join(", ");
    document.getElementById("dropped").textContent = dropped ? `dropped: ${dropped}` : "";
    document.body.dataset.updates = String(Number(document.body.dataset.updates) + 1);
  });
}

connect();
