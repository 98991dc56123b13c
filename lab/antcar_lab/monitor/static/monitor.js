// The antcar monitor page: draws each snapshot from /events; the e-stop posts to /estop.
"use strict";

const MBON_COLOURS = ["#1565c0", "#e65100", "#64b5f6", "#ffb74d", "#2e7d32"];
const LABEL_COLOURS = { left: "#1565c0", right: "#e65100", nest: "#2e7d32" };

function text(id, value) {
  document.getElementById(id).textContent = value;
}

function fixed(value, digits = 3) {
  return value === null || value === undefined ? "-" : Number(value).toFixed(digits);
}

function drawThumbnail(thumbnail) {
  const canvas = document.getElementById("thumbnail");
  if (!thumbnail) return;
  canvas.width = thumbnail.width;
  canvas.height = thumbnail.height;
  const ctx = canvas.getContext("2d");
  const image = ctx.createImageData(thumbnail.width, thumbnail.height);
  thumbnail.pixels.forEach((level, i) => {
    image.data.set([level, level, level, 255], i * 4);
  });
  ctx.putImageData(image, 0, 0);
  text("thumbnail-step", thumbnail.step);
}

function drawMbon(mbon) {
  const canvas = document.getElementById("mbon");
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  const n = mbon.unfamiliarity.length;
  const table = document.getElementById("mbon-values");
  if (!table.rows.length) {
    table.innerHTML = mbon.names.map((name, k) =>
      `<tr><td style="color:${MBON_COLOURS[k]}">${name}</td>` +
      `<td id="mbon-${name}">-</td></tr>`).join("");
  }
  mbon.names.forEach((name, k) => {
    text(`mbon-${name}`, fixed(n ? mbon.unfamiliarity[n - 1][k] : null));
  });
  if (n < 2) return;
  mbon.names.forEach((_, k) => {
    ctx.strokeStyle = MBON_COLOURS[k];
    ctx.beginPath();
    mbon.unfamiliarity.forEach((values, i) => {
      const x = (i / (n - 1)) * canvas.width;
      const y = (1 - values[k]) * (canvas.height - 4) + 2;
      if (i === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
    });
    ctx.stroke();
  });
}

function drawHomeVector(vector) {
  const canvas = document.getElementById("home-vector");
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  if (!vector) return;
  text("hv-distance", fixed(vector.distance, 2));
  text("hv-bearing", fixed(vector.nest_bearing, 2));
  text("hv-label", vector.valid ? vector.label : "invalid");
  // The car points up; the nest is `nest_bearing` to its left.
  const c = canvas.width / 2;
  const angle = -Math.PI / 2 - vector.nest_bearing;
  ctx.strokeStyle = vector.valid ? "#2e7d32" : "#999";
  ctx.lineWidth = 3;
  ctx.beginPath();
  ctx.moveTo(c, c);
  ctx.lineTo(c + 0.8 * c * Math.cos(angle), c + 0.8 * c * Math.sin(angle));
  ctx.stroke();
  ctx.fillStyle = "#fff";
  ctx.fillRect(c - 4, c - 8, 8, 16);
}

function drawTrack(track, learned, contacts) {
  const canvas = document.getElementById("track");
  const ctx = canvas.getContext("2d");
  ctx.clearRect(0, 0, canvas.width, canvas.height);
  text("track-points", track.length);
  text("learned-views", learned.length);
  text("contacts", contacts.length);
  const points = track.concat(learned.map((v) => [v[0], v[1]]), contacts);
  if (!points.length) return;
  const xs = points.map((p) => p[0]);
  const ys = points.map((p) => p[1]);
  const x0 = Math.min(...xs), y0 = Math.min(...ys);
  const span = Math.max(Math.max(...xs) - x0, Math.max(...ys) - y0, 1);
  const scale = (canvas.width - 20) / span;
  const at = (p) => [10 + (p[0] - x0) * scale, canvas.height - 10 - (p[1] - y0) * scale];
  learned.forEach((v) => {
    const [x, y] = at(v);
    ctx.fillStyle = LABEL_COLOURS[v[2]] || "#000";
    ctx.beginPath();
    ctx.arc(x, y, 2.5, 0, 2 * Math.PI);
    ctx.fill();
  });
  ctx.strokeStyle = "#333";
  ctx.beginPath();
  track.forEach((p, i) => {
    const [x, y] = at(p);
    // A jump (the car placed at a release point) starts a new line.
    const jump = i === 0 || Math.hypot(p[0] - track[i - 1][0], p[1] - track[i - 1][1]) > 1;
    if (jump) ctx.moveTo(x, y); else ctx.lineTo(x, y);
  });
  ctx.stroke();
  ctx.fillStyle = "#000";  // where the car ran into the world, as in the homing plots
  contacts.forEach((p) => {
    const [x, y] = at(p);
    ctx.fillRect(x - 4, y - 4, 8, 8);
  });
}

function drawServices(services) {
  const table = document.getElementById("services");
  if (!table.rows.length) {
    table.innerHTML = Object.keys(services).map((name) =>
      `<tr><td>${name}</td><td id="service-${name}">-</td></tr>`).join("");
  }
  Object.entries(services).forEach(([name, up]) => {
    const cell = document.getElementById(`service-${name}`);
    cell.textContent = up ? "live" : "DOWN";
    cell.className = up ? "up" : "down";
  });
}

function show(snapshot) {
  text("robot", snapshot.robot);
  drawThumbnail(snapshot.thumbnail);
  drawMbon(snapshot.mbon);
  const state = snapshot.state || {};
  text("mode", state.mode || "-");
  text("steering", fixed(state.steering));
  text("throttle", fixed(state.throttle));
  const applied = snapshot.applied || {};
  text("applied-steering", fixed(applied.steering));
  text("applied-throttle", fixed(applied.throttle));
  text("applied-source", applied.source || "-");
  text("speed", fixed(snapshot.pose && snapshot.pose.speed));
  drawHomeVector(snapshot.home_vector);
  drawTrack(snapshot.track, snapshot.learned, snapshot.contacts);
  drawServices(snapshot.services);
}

async function sendEstop(action) {
  const response = await fetch("/estop", {
    method: "POST", headers: { "Content-Type": "application/json" },
    body: JSON.stringify({ action }),
  });
  const body = await response.json();
  text("estop-result", response.ok ? `e-stop ${body.sent} sent` : body.error);
}

document.getElementById("estop").addEventListener("click", () => sendEstop("engage"));
document.getElementById("release").addEventListener("click", () => sendEstop("release"));

const events = new EventSource("/events");
events.onopen = () => text("connection", "live");
events.onerror = () => text("connection", "disconnected, retrying");
events.onmessage = (event) => show(JSON.parse(event.data));
