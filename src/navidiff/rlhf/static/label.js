// navidiff labelling page: animates the two segments of a query and posts the answer.
// Frames (one per 0.25 s step, see label_server.py): robot [x, y, r], goal [x, y],
// people [[x, y, r, is_static]], absorbing (padding after the episode ended), event.
"use strict";
(function () {
  const EVENT_NAMES = ["running", "success", "collision", "timeout"];
  const EVENT_COLOURS = ["#222", "#2ca02c", "#d62728", "#9467bd"];
  const COLOURS = { robot: "#1f77b4", trail: "rgba(31,119,180,0.45)", goal: "#d62728",
                    human: "rgba(255,127,14,0.75)", static: "rgba(127,127,127,0.85)" };
  const HOLD_MS = 1000; // pause on the last frame before the loop restarts
  const STORE_KEY = "navidiff.annotator";

  const $ = (id) => document.getElementById(id);
  const canvases = { left: $("left"), right: $("right") };
  const buttons = { left: $("btn-left"), right: $("btn-right"), equal: $("btn-equal"), skip: $("btn-skip") };
  const statusEl = $("status"), remainingEl = $("remaining"), annotatorEl = $("annotator");

  let query = null;   // current payload of /api/query (null while loading or done)
  let busy = false;   // an answer is in flight
  let view = null;    // world -> canvas transform shared by both sides
  let startMs = 0;
  let drawn = 0;      // frames drawn since page load (data-frame)
  let lastStep = -1;

  try { annotatorEl.value = localStorage.getItem(STORE_KEY) || ""; } catch (e) { /* storage disabled */ }
  annotatorEl.addEventListener("input", () => {
    try { localStorage.setItem(STORE_KEY, annotatorEl.value.trim()); } catch (e) { /* storage disabled */ }
  });
  annotatorEl.addEventListener("keydown", (ev) => { if (ev.key === "Enter") annotatorEl.blur(); });

  function setStatus(text, cls) { statusEl.textContent = text; statusEl.className = cls || ""; }
  function setEnabled(on) { for (const b of Object.values(buttons)) b.disabled = !on; }

  // One square view over every position of both segments, so distances compare across sides.
  function makeView(frames, canvas) {
    let x0 = Infinity, y0 = Infinity, x1 = -Infinity, y1 = -Infinity;
    const add = (x, y, r) => { x0 = Math.min(x0, x - r); x1 = Math.max(x1, x + r);
                               y0 = Math.min(y0, y - r); y1 = Math.max(y1, y + r); };
    for (const f of frames) {
      add(f.robot[0], f.robot[1], f.robot[2]);
      add(f.goal[0], f.goal[1], 0.2);
      for (const p of f.people) add(p[0], p[1], p[2]);
    }
    if (!isFinite(x0)) { x0 = y0 = -1; x1 = y1 = 1; }
    const pad = 0.3, span = Math.max(x1 - x0, y1 - y0, 1) + 2 * pad;
    const cx = (x0 + x1) / 2, cy = (y0 + y1) / 2, size = Math.min(canvas.width, canvas.height);
    const s = size / span;
    return { s, px: (x) => canvas.width / 2 + (x - cx) * s, py: (y) => canvas.height / 2 - (y - cy) * s };
  }

  function endEvent(frames) {
    for (let t = frames.length - 1; t >= 0; t--) {
      if (!frames[t].absorbing && frames[t].event) return frames[t].event;
    }
    for (const f of frames) if (f.absorbing && f.event) return f.event;
    return 0;
  }

  function disk(ctx, x, y, r, fill, stroke) {
    ctx.beginPath(); ctx.arc(view.px(x), view.py(y), Math.max(r * view.s, 2), 0, 2 * Math.PI);
    ctx.fillStyle = fill; ctx.fill();
    if (stroke) { ctx.strokeStyle = stroke; ctx.lineWidth = 1; ctx.stroke(); }
  }

  function drawSide(side, step) {
    const canvas = canvases[side], ctx = canvas.getContext("2d"), frames = query[side];
    const t = Math.min(step, frames.length - 1), f = frames[t];
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    // grid every metre
    ctx.strokeStyle = "#eee"; ctx.lineWidth = 1;
    for (let g = -50; g <= 50; g++) {
      const gx = view.px(g), gy = view.py(g);
      if (gx >= 0 && gx <= canvas.width) { ctx.beginPath(); ctx.moveTo(gx, 0); ctx.lineTo(gx, canvas.height); ctx.stroke(); }
      if (gy >= 0 && gy <= canvas.height) { ctx.beginPath(); ctx.moveTo(0, gy); ctx.lineTo(canvas.width, gy); ctx.stroke(); }
    }
    // goal marker (a cross)
    const gx = view.px(f.goal[0]), gy = view.py(f.goal[1]);
    ctx.strokeStyle = COLOURS.goal; ctx.lineWidth = 3;
    ctx.beginPath(); ctx.moveTo(gx - 8, gy - 8); ctx.lineTo(gx + 8, gy + 8);
    ctx.moveTo(gx - 8, gy + 8); ctx.lineTo(gx + 8, gy - 8); ctx.stroke();
    // people and static obstacles
    for (const p of f.people) {
      if (p[3]) disk(ctx, p[0], p[1], p[2], COLOURS.static, "#444");
      else disk(ctx, p[0], p[1], p[2], COLOURS.human, "#a55a00");
    }
    // robot trail up to this step, then the robot
    ctx.strokeStyle = COLOURS.trail; ctx.lineWidth = 3; ctx.beginPath();
    for (let k = 0; k <= t; k++) {
      const x = view.px(frames[k].robot[0]), y = view.py(frames[k].robot[1]);
      if (k === 0) ctx.moveTo(x, y); else ctx.lineTo(x, y);
    }
    ctx.stroke();
    disk(ctx, f.robot[0], f.robot[1], f.robot[2], COLOURS.robot, "#0b3c61");
    // step counter and events
    ctx.fillStyle = "#222"; ctx.font = "14px system-ui, sans-serif"; ctx.textAlign = "left";
    ctx.fillText(`step ${t + 1}/${frames.length}  (${((t + 1) * query.dt).toFixed(2)} s)`, 8, 18);
    if (!f.absorbing && f.event) {
      ctx.fillStyle = EVENT_COLOURS[f.event] || "#222"; ctx.textAlign = "right";
      ctx.fillText(EVENT_NAMES[f.event] || `event ${f.event}`, canvas.width - 8, 18);
    }
    if (f.absorbing) {
      const ev = endEvent(frames);
      ctx.fillStyle = "rgba(0,0,0,0.35)"; ctx.fillRect(0, 0, canvas.width, canvas.height);
      ctx.fillStyle = "#fff"; ctx.font = "bold 22px system-ui, sans-serif"; ctx.textAlign = "center";
      ctx.fillText(`episode ended: ${EVENT_NAMES[ev] || "ended"}`, canvas.width / 2, canvas.height / 2);
    }
    canvas.dataset.step = String(t);
    canvas.dataset.frame = String(drawn);
    canvas.dataset.absorbing = f.absorbing ? "1" : "0";
  }

  function tick(now) {
    if (query) {
      const n = Math.max(query.left.length, query.right.length), stepMs = query.dt * 1000;
      const period = n * stepMs + HOLD_MS;
      const step = Math.min(Math.floor(((now - startMs) % period) / stepMs), n - 1);
      if (step !== lastStep) {
        lastStep = step; drawn += 1;
        drawSide("left", step); drawSide("right", step);
      }
    }
    requestAnimationFrame(tick);
  }

  function show(payload) {
    remainingEl.textContent = String(payload.remaining ?? 0);
    if (payload.done) {
      query = null;
      document.body.dataset.queryId = "done";
      for (const c of Object.values(canvases)) c.getContext("2d").clearRect(0, 0, c.width, c.height);
      $("left-info").textContent = $("right-info").textContent = "";
      setEnabled(false);
      setStatus("All queries are labelled: done. Thank you!", "done");
      return;
    }
    query = payload;
    view = makeView(payload.left.concat(payload.right), canvases.left);
    startMs = performance.now(); lastStep = -1;
    $("left-info").textContent = `(${payload.left_id})`;
    $("right-info").textContent = `(${payload.right_id})`;
    document.body.dataset.queryId = String(payload.query_id);
    setEnabled(true);
    setStatus(`Query ${payload.query_id}: which robot behaved better?`);
  }

  async function request(method, url, body) {
    const init = { method, headers: {} };
    if (body !== undefined) { init.headers["Content-Type"] = "application/json"; init.body = JSON.stringify(body); }
    const res = await fetch(url, init);
    let data = null;
    try { data = await res.json(); } catch (e) { data = { error: `HTTP ${res.status}` }; }
    return { ok: res.ok, status: res.status, data };
  }

  async function load() {
    busy = true; setEnabled(false);
    try {
      const r = await request("GET", "/api/query");
      if (!r.ok) throw new Error(r.data.error || `HTTP ${r.status}`);
      show(r.data);
    } catch (e) {
      setStatus(`Could not load a query: ${e.message}`, "error");
    } finally { busy = false; }
  }

  async function answer(choice) {
    if (busy || !query) return;
    busy = true; setEnabled(false);
    const qid = query.query_id;
    setStatus(`Saving "${choice}" for query ${qid}...`);
    try {
      const r = await request("POST", "/api/answer",
                              { query_id: qid, choice, annotator: annotatorEl.value.trim() });
      if (r.ok) { show(r.data); busy = false; return; }
      if (r.status === 409 || r.status === 404) {  // answered elsewhere meanwhile: move on
        busy = false; await load();
        setStatus(`Query ${qid} was already answered; here is the next one.`);
        return;
      }
      throw new Error(r.data.error || `HTTP ${r.status}`);
    } catch (e) {
      setStatus(`Could not save the answer: ${e.message}`, "error");
      setEnabled(true);
    }
    busy = false;
  }

  for (const [choice, btn] of Object.entries(buttons)) btn.addEventListener("click", () => answer(choice));

  const KEYS = { ArrowLeft: "left", ArrowRight: "right", ArrowDown: "equal", e: "equal", E: "equal", s: "skip", S: "skip" };
  document.addEventListener("keydown", (ev) => {
    if (ev.repeat || ev.ctrlKey || ev.metaKey || ev.altKey) return;
    const tag = ev.target && ev.target.tagName;
    if (tag === "INPUT" || tag === "TEXTAREA") return;  // typing the name
    const choice = KEYS[ev.key];
    if (!choice) return;
    ev.preventDefault();
    answer(choice);
  });

  requestAnimationFrame(tick);
  load();
})();
