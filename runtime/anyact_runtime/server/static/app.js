// AnyAct browser page: plain JS, no build step. Talks to the server's JSON API only.
"use strict";

const JOINTS = ["root", "head", "l_elbow", "l_wrist", "r_elbow", "r_wrist", "l_knee", "l_ankle", "r_knee", "r_ankle"];
const COLOURS = {
  root: "#ffffff", head: "#ffd400", l_elbow: "#ff7f0e", l_wrist: "#d62728", r_elbow: "#17becf",
  r_wrist: "#1f77b4", l_knee: "#bcbd22", l_ankle: "#2ca02c", r_knee: "#e377c2", r_ankle: "#9467bd",
};
const HIT_RADIUS = 10; // CSS pixels: pressing this close to a point drags it

const $ = (id) => document.getElementById(id);

const state = {
  file: null,        // the chosen video File
  info: null,        // the server's probe: fps, frame_count, width, height
  frame: 0,
  points: {},        // frame -> {joint: [x, y]} in native video pixels
  active: JOINTS[0], // the joint the next click places
  drag: null,        // {joint} while dragging
  job: null,
  pollTimer: null,
  report: null,      // the last job's honesty report (lost spans), drawn under the slider
};

// ---- helpers ---------------------------------------------------------------------------
function setText(id, text) { $(id).textContent = text; }

async function readError(resp) {
  try {
    const body = await resp.json();
    return body.error || JSON.stringify(body);
  } catch (e) {
    return `HTTP ${resp.status}`;
  }
}

function showMessage(text, kind) {
  const m = $("message");
  m.textContent = text || "";
  m.className = kind || "";
}

function nativeSize() {
  if (state.info) return [state.info.width, state.info.height];
  const v = $("video");
  return [v.videoWidth || 1, v.videoHeight || 1];
}

// ---- health ----------------------------------------------------------------------------
async function checkHealth() {
  try {
    const r = await fetch("/health");
    const h = await r.json();
    setText("health", `server ${h.status}: ${h.workers.ready}/${h.workers.configured} worker(s) ready, ` +
      `${h.queue.queued} queued, ${h.queue.running} running`);
  } catch (e) {
    setText("health", "server unreachable");
  }
}

// ---- the clip --------------------------------------------------------------------------
async function onVideoChosen() {
  const f = $("video-file").files[0];
  state.file = f || null;
  state.info = null;
  state.points = {};
  state.frame = 0;
  clearHonesty();
  if (!f) { $("stage").hidden = true; $("scrub").hidden = true; $("keypoint-section").hidden = true; return; }
  $("cue-file").value = "";
  setText("video-info", "checking the clip…");
  const v = $("video");
  v.src = URL.createObjectURL(f);
  const form = new FormData();
  form.append("video", f, f.name);
  const r = await fetch("/probe", { method: "POST", body: form });
  if (!r.ok) {
    setText("video-info", "");
    showMessage(await readError(r), "error");
    return;
  }
  state.info = await r.json();
  const i = state.info;
  setText("video-info", `${i.width}×${i.height} px, ${i.fps.toFixed(2)} fps, ${i.frame_count} frames ` +
    `(${i.duration.toFixed(2)} s)`);
  showMessage("");
  $("frame").max = String(Math.max(0, i.frame_count - 1));
  $("frame").value = "0";
  $("stage").hidden = false;
  $("scrub").hidden = false;
  $("keypoint-section").hidden = false;
  $("stage").dataset.ready = "0";
  const ready = () => { layoutOverlay(); seekTo(0); };
  if (v.readyState >= 1) ready(); else v.addEventListener("loadedmetadata", ready, { once: true });
  renderLegend();
  renderPoints();
}

function onVideoError() {
  if (!state.file) return;
  showMessage("this browser cannot display the clip's codec, so keypoints cannot be clicked; you can still " +
    "submit it (the server reads it), or re-encode it as H.264 MP4 or WebM", "warn");
  $("stage").dataset.ready = "error";
}

function layoutOverlay() {
  const v = $("video"), c = $("overlay");
  const [w, h] = nativeSize();
  const avail = $("input-section").clientWidth || 720;
  const cssW = Math.max(160, Math.min(720, avail));
  const cssH = cssW * h / w;
  v.style.width = cssW + "px";
  v.style.height = cssH + "px";
  c.style.width = cssW + "px";
  c.style.height = cssH + "px";
  const dpr = window.devicePixelRatio || 1;
  c.width = Math.round(cssW * dpr);
  c.height = Math.round(cssH * dpr);
  draw();
}

function seekTo(frame) {
  const i = state.info;
  if (!i) return;
  frame = Math.max(0, Math.min(i.frame_count - 1, Math.round(frame)));
  state.frame = frame;
  $("frame").value = String(frame);
  setText("frame-number", String(frame));
  const v = $("video");
  const t = (frame + 0.5) / i.fps;
  $("stage").dataset.ready = "0";
  const done = () => { $("stage").dataset.ready = "1"; draw(); };
  if (Math.abs(v.currentTime - t) < 1e-4) { done(); } else {
    v.addEventListener("seeked", done, { once: true });
    try { v.currentTime = Math.min(t, Math.max(0, (v.duration || t) - 1e-3)); } catch (e) { done(); }
  }
  renderLegend();
  draw();
}

// ---- keypoints -------------------------------------------------------------------------
function framePoints(create) {
  if (!state.points[state.frame] && create) state.points[state.frame] = {};
  return state.points[state.frame] || {};
}

function renderLegend() {
  const ol = $("legend");
  ol.innerHTML = "";
  const pts = framePoints(false);
  for (const j of JOINTS) {
    const li = document.createElement("li");
    const b = document.createElement("button");
    b.type = "button";
    b.id = "joint-" + j;
    b.dataset.joint = j;
    b.setAttribute("aria-pressed", String(state.active === j));
    b.className = (state.active === j ? "active " : "") + (pts[j] ? "placed" : "");
    const sw = document.createElement("span");
    sw.className = "swatch";
    sw.style.background = COLOURS[j];
    b.appendChild(sw);
    b.appendChild(document.createTextNode(" " + j + (pts[j] ? ` (${pts[j][0].toFixed(1)}, ${pts[j][1].toFixed(1)})` : "")));
    b.addEventListener("click", () => { state.active = j; renderLegend(); });
    li.appendChild(b);
    ol.appendChild(li);
  }
}

function keypointObject() {
  const keyframes = [];
  for (const f of Object.keys(state.points).map(Number).sort((a, b) => a - b)) {
    const pts = state.points[f];
    if (Object.keys(pts).length) keyframes.push({ frame: f, points: pts });
  }
  if (!keyframes.length) return null;
  return keyframes.length === 1 ? keyframes[0] : { keyframes };
}

function renderPoints() {
  const kp = keypointObject();
  $("points-json").textContent = kp ? JSON.stringify(kp) : "{}";
  let n = 0;
  for (const f in state.points) n += Object.keys(state.points[f]).length;
  setText("points-summary", n ? `${n} point(s) on ${Object.keys(state.points).filter((f) =>
    Object.keys(state.points[f]).length).length} frame(s)` : "no points (the server picks a keypoint head)");
  renderLegend();
  renderKeyframeMarks();
  draw();
}

function toNative(ev) {
  const rect = $("overlay").getBoundingClientRect();
  const [w, h] = nativeSize();
  const x = (ev.clientX - rect.left) * w / rect.width;
  const y = (ev.clientY - rect.top) * h / rect.height;
  return [Math.min(w, Math.max(0, x)), Math.min(h, Math.max(0, y))];
}

function toCss(p) {
  const rect = $("overlay").getBoundingClientRect();
  const [w, h] = nativeSize();
  return [p[0] * rect.width / w, p[1] * rect.height / h];
}

function hitTest(ev) {
  const rect = $("overlay").getBoundingClientRect();
  const cx = ev.clientX - rect.left, cy = ev.clientY - rect.top;
  let best = null, bestD = HIT_RADIUS;
  const pts = framePoints(false);
  for (const j of Object.keys(pts)) {
    const [px, py] = toCss(pts[j]);
    const d = Math.hypot(px - cx, py - cy);
    if (d <= bestD) { best = j; bestD = d; }
  }
  return best;
}

function round2(p) { return [Math.round(p[0] * 100) / 100, Math.round(p[1] * 100) / 100]; }

function onPointerDown(ev) {
  if (!state.info) return;
  ev.preventDefault();
  const hit = hitTest(ev);
  const pts = framePoints(true);
  if (hit) {
    state.drag = { joint: hit };
    state.active = hit;
  } else {
    const j = state.active;
    pts[j] = round2(toNative(ev));
    state.drag = { joint: j };
    const next = JOINTS.find((k) => !pts[k]);
    state.pendingActive = next || j;
  }
  try { $("overlay").setPointerCapture(ev.pointerId); } catch (e) { /* synthetic events */ }
  renderPoints();
}

function onPointerMove(ev) {
  if (!state.drag) return;
  framePoints(true)[state.drag.joint] = round2(toNative(ev));
  renderPoints();
}

function onPointerUp(ev) {
  if (!state.drag) return;
  framePoints(true)[state.drag.joint] = round2(toNative(ev));
  state.drag = null;
  if (state.pendingActive) { state.active = state.pendingActive; state.pendingActive = null; }
  renderPoints();
}

function draw() {
  const c = $("overlay");
  const ctx = c.getContext("2d");
  ctx.clearRect(0, 0, c.width, c.height);
  if (!state.info) return;
  const dpr = window.devicePixelRatio || 1;
  const pts = framePoints(false);
  for (const j of Object.keys(pts)) {
    const [x, y] = toCss(pts[j]);
    ctx.beginPath();
    ctx.arc(x * dpr, y * dpr, 5 * dpr, 0, 2 * Math.PI);
    ctx.fillStyle = COLOURS[j];
    ctx.fill();
    ctx.lineWidth = 1.5 * dpr;
    ctx.strokeStyle = "#000";
    ctx.stroke();
    ctx.font = `${11 * dpr}px sans-serif`;
    ctx.fillStyle = "#fff";
    ctx.fillText(j, (x + 7) * dpr, (y - 6) * dpr);
  }
}

// ---- honesty: where the cue lost joints (the job's report), on the scrub bar ------------------
// The report (vfe.cue_report, in job.result.extract.report of a done video job): per clicked joint
// the valid share and the lost spans [first, last] in video frames, the weak spans (frames where
// less than 60% of the joints are valid) and the frames where a keyframe would help. A job that
// failed because the cue was too sparse carries the same report in job.result.extract.report (a job
// stored by an older server has only its message, which names the same things: read from it).
const MIN_VALID = 0.6;

function frameFraction(f) {
  const n = state.info ? state.info.frame_count : 1;
  return n > 1 ? Math.min(1, Math.max(0, f / (n - 1))) : 0;
}

function spanStyle(el, a, b) {
  const n = state.info ? state.info.frame_count : 1;
  const lo = frameFraction(a - 0.5), hi = frameFraction(b + 0.5);
  el.style.left = (100 * lo).toFixed(3) + "%";
  el.style.width = (100 * Math.max(hi - lo, n > 1 ? 1 / (n - 1) : 1)).toFixed(3) + "%";
}

function renderKeyframeMarks() {
  const box = $("keyframe-marks");
  if (!box) return;
  box.innerHTML = "";
  if (!state.info) return;
  for (const f of Object.keys(state.points).map(Number)) {
    if (!Object.keys(state.points[f]).length) continue;
    const m = document.createElement("span");
    m.className = "keyframe-mark";
    m.dataset.frame = String(f);
    m.style.left = (100 * frameFraction(f)).toFixed(3) + "%";
    m.title = `keyframe: frame ${f}`;
    box.appendChild(m);
  }
}

function parseSparseMessage(msg) {
  // "...only 45% of the cue is valid (60% needed; lost: root in frames 10-50, 60 ...; head in frames 3-9).
  //  A keyframe would help at frame(s) 120 (4 s), 200 (6.67 s): click ..."
  if (!msg || !/of the cue is valid/.test(msg)) return null;
  const rep = { lost_spans: {}, weak_spans: [], suggest_keyframes: [], valid_share: {}, from_message: true };
  const share = msg.match(/only (\d+)% of the cue is valid/);
  if (share) rep.cue_valid_share = Number(share[1]) / 100;
  const lost = msg.match(/lost: (.*?)\)\. A keyframe/);
  if (lost) {
    for (const part of lost[1].split("; ")) {
      const m = part.match(/^(\w+) in frames (.*)$/);
      if (!m || !JOINTS.includes(m[1])) continue;
      rep.lost_spans[m[1]] = m[2].replace(" ...", "").split(", ").map((t) => t.split("-").map(Number))
        .filter((ab) => ab.every(Number.isFinite)).map((ab) => [ab[0], ab.length > 1 ? ab[1] : ab[0]]);
    }
  }
  const help = msg.match(/would help at frame\(s\) ([^:]*):/);
  if (help) rep.suggest_keyframes = [...help[1].matchAll(/(\d+) \(/g)].map((m) => Number(m[1]));
  return rep;
}

function clearHonesty() {
  state.report = null;
  const bar = $("lost-bar");
  if (!bar) return;
  bar.innerHTML = "";
  bar.hidden = true;
  $("honesty").hidden = true;
  $("lost-list").innerHTML = "";
  setText("honesty-summary", "");
  setText("honesty-hint", "");
}

function goToSpan(joint, a, b, interpolated) {
  const mid = Math.round((a + b) / 2);
  if (JOINTS.includes(joint)) state.active = joint;
  seekTo(mid);
  if (interpolated) {
    setText("honesty-hint", `Frame ${mid}: ${joint} was not tracked here (frames ${a}–${b}): it is placed on the ` +
      `straight line between the keyframes around it. If it is off, click ${joint} where it really is ` +
      `(a keyframe), then re-run.`);
  } else {
    const who = JOINTS.includes(joint) ? `${joint} was lost here (frames ${a}–${b})` :
      `the cue is weak here (frames ${a}–${b})`;
    setText("honesty-hint", `Frame ${mid}: ${who}. Click ${JOINTS.includes(joint) ? joint : "the joints"} ` +
      `(and any other joints you can see) to add a keyframe, then re-run.`);
  }
  $("honesty").dataset.frame = String(mid);
}

function spanButton(joint, a, b, cls) {
  // cls: "" (a joint lost), "weak" (the cue under 60% valid) or "interp" (a joint interpolated
  // between two close keyframes: in the cue, but not tracked)
  const interp = cls === "interp";
  const s = document.createElement("button");
  s.type = "button";
  s.className = interp ? "interp-span" : "lost-span" + (cls ? " " + cls : "");
  s.dataset.joint = joint;
  s.dataset.first = String(a);
  s.dataset.last = String(b);
  if (JOINTS.includes(joint)) s.style.backgroundColor = COLOURS[joint];
  s.title = interp ? `${joint} interpolated between keyframes in frames ${a}–${b} (not tracked): click to go there and check it` :
    `${JOINTS.includes(joint) ? `${joint} lost` : "cue weak (< 60% of the joints valid)"} in frames ${a}–${b}: ` +
    `click to go there and add a keyframe`;
  s.setAttribute("aria-label", s.title);
  s.addEventListener("click", () => goToSpan(joint, a, b, interp));
  return s;
}

function showHonesty(rep, job) {
  clearHonesty();
  if (!rep || !state.info) return;
  const vi = job && job.inputs && job.inputs.video && job.inputs.video.info;
  if (vi && vi.frame_count && vi.frame_count !== state.info.frame_count) return; // another clip's job
  state.report = rep;
  const last = state.info.frame_count - 1;
  const stride = Math.max(1, rep.stride || 1);
  const span = (ab) => [Math.max(0, ab[0]), Math.min(last, ab[1] + stride - 1)];
  const bar = $("lost-bar"), list = $("lost-list");
  const rows = [];  // [joint, lost or weak spans, class, interpolated spans]: one row a joint
  if ((rep.weak_spans || []).length) rows.push(["cue", rep.weak_spans.map(span), "weak", []]);
  for (const j of JOINTS) {
    const spans = (rep.lost_spans || {})[j] || [], interp = (rep.interpolated_spans || {})[j] || [];
    if (spans.length || interp.length) rows.push([j, spans.map(span), "", interp.map(span)]);
  }
  for (const [j, spans, cls, interp] of rows) {
    const row = document.createElement("div");
    row.className = "lost-row";
    row.dataset.joint = j;
    for (const [group, c] of [[interp, "interp"], [spans, cls]]) {
      for (const [a, b] of group) {
        const s = spanButton(j, a, b, c);
        spanStyle(s, a, b);
        row.appendChild(s);
      }
    }
    bar.appendChild(row);
  }
  bar.hidden = rows.length === 0;
  const listSpans = (li, j, spans, cls, interp) => {
    for (const [a, b] of spans.slice(0, 8)) {
      const btn = document.createElement("button");
      btn.type = "button";
      btn.className = cls;
      btn.textContent = a === b ? `${a}` : `${a}–${b}`;
      btn.addEventListener("click", () => goToSpan(j, a, b, interp));
      li.appendChild(btn);
    }
    if (spans.length > 8) li.appendChild(document.createTextNode(` and ${spans.length - 8} more`));
  };
  for (const [j, spans, , interp] of rows) {
    const vs = (rep.valid_share || {})[j];
    if (spans.length) {
      const li = document.createElement("li");
      li.appendChild(document.createTextNode(j === "cue" ? "weak cue (< 60% of the joints valid) in frames " :
        `${j}${vs !== undefined ? ` (valid ${Math.round(100 * vs)}%)` : ""} lost in frames `));
      listSpans(li, j, spans, "lost-go", false);
      list.appendChild(li);
    }
    if (interp.length) {
      const li = document.createElement("li");
      li.appendChild(document.createTextNode(`${j} interpolated between keyframes (not tracked) in frames `));
      listSpans(li, j, interp, "interp-go", true);
      list.appendChild(li);
    }
  }
  const lostRows = rows.filter((r) => r[1].length).length;
  const sugg = rep.suggest_keyframes || [];
  if (sugg.length) {
    const li = document.createElement("li");
    li.appendChild(document.createTextNode("a keyframe would help at frame "));
    for (const f of sugg) {
      const btn = document.createElement("button");
      btn.type = "button";
      btn.className = "suggest-go";
      btn.textContent = String(f);
      btn.addEventListener("click", () => goToSpan("cue", f, f));
      li.appendChild(btn);
    }
    list.appendChild(li);
  }
  const share = rep.cue_valid_share;
  const pct = share !== undefined ? `${Math.round(100 * share)}% of the cue is valid` : "the cue is too sparse";
  const interpNote = rows.some((r) => r[3].length) ? " Paler spans are joints interpolated between two close " +
    "keyframes, not tracked: check them there." : "";
  $("honesty").className = lostRows ? "" : "ok";
  setText("honesty-summary", lostRows ?
    `${pct} (${Math.round(100 * MIN_VALID)}% needed). Lost spans are marked under the frame slider: click one ` +
    `to go to its middle frame, click the joints there (a keyframe), then re-run.` + interpNote :
    rows.length ? `${pct}: every clicked joint was tracked in every frame, or interpolated between close ` +
    `keyframes where the tracker lost it.` + interpNote : `${pct}: every clicked joint was tracked in every frame.`);
  $("rerun").hidden = !state.file;
  $("honesty").hidden = false;
}

function reportOf(job) {
  if (job.status === "done") {
    const ex = (job.result || {}).extract || {};
    return ex.report ? { ...ex.report, interpolated_spans: ex.interpolated_spans || {} } : null;
  }
  if (job.status === "failed") return ((job.result || {}).extract || {}).report || parseSparseMessage(job.message);
  return null;
}

// ---- submit and poll -------------------------------------------------------------------
function numberOrNull(id) {
  const v = $(id).value.trim();
  if (v === "") return null;
  const n = Number(v);
  return Number.isFinite(n) ? n : NaN;
}

function options() {
  const o = {
    seed: numberOrNull("seed") ?? 0,
    cond_scale: numberOrNull("cond-scale") ?? 4,
    cue_scale: numberOrNull("cue-scale") ?? 2,
  };
  if ($("preview").checked) o.preview = $("preview-format").value;
  if ($("allow-sparse").checked && state.file) o.allow_sparse = true;
  if ($("reanchor").checked && state.file && keypointObject()) o.reanchor = true;
  const jh = numberOrNull("jump-height"), as = numberOrNull("arm-spread"), s = numberOrNull("seconds");
  if (jh !== null) o.jump_height = jh;
  if (as !== null) o.arm_spread = as;
  if (s !== null && !state.file && !$("cue-file").files[0]) o.seconds = s;
  for (const k of Object.keys(o)) {
    if (typeof o[k] === "number" && Number.isNaN(o[k])) throw new Error(`${k} is not a number`);
  }
  return o;
}

async function submit() {
  showMessage("");
  $("warnings").innerHTML = "";
  $("result").hidden = true;
  let opts;
  try { opts = options(); } catch (e) { showMessage(e.message, "error"); return; }
  const form = new FormData();
  const text = $("text").value.trim();
  if (text) form.append("text", text);
  if (state.file) {
    form.append("video", state.file, state.file.name);
    const kp = keypointObject();
    if (kp) form.append("keypoints", JSON.stringify(kp));
  } else if ($("cue-file").files[0]) {
    const c = $("cue-file").files[0];
    form.append("cue", c, c.name);
  }
  form.append("options", JSON.stringify(opts));
  $("submit").disabled = true;
  // the previous job's state must not be read as this one's (a re-run after a failed job)
  $("status").dataset.status = "uploading";
  setText("status", "uploading…");
  try {
    const r = await fetch("/jobs", { method: "POST", body: form });
    if (r.status !== 202) {
      const msg = await readError(r);
      setText("status", `rejected (${r.status})`);
      $("status").dataset.status = "rejected";
      showMessage(msg, "error");
      return;
    }
    const j = await r.json();
    state.job = j.id;
    setText("job-id", j.id);
    setText("status", "queued");
    $("status").dataset.status = "queued";
    poll();
  } catch (e) {
    setText("status", "error");
    $("status").dataset.status = "error";
    showMessage(String(e), "error");
  } finally {
    $("submit").disabled = false;
  }
}

async function poll() {
  clearTimeout(state.pollTimer);
  if (!state.job) return;
  const id = state.job;
  let job;
  try {
    const r = await fetch(`/jobs/${id}`);
    if (!r.ok) { showMessage(await readError(r), "error"); return; }
    job = await r.json();
  } catch (e) {
    state.pollTimer = setTimeout(poll, 1000);
    return;
  }
  if (id !== state.job) return;
  $("progress").value = job.progress || 0;
  $("status").textContent = job.status + (job.stage && job.stage !== job.status ? ` (${job.stage})` : "") +
    ` ${Math.round((job.progress || 0) * 100)}%`;
  $("status").dataset.status = job.status;
  $("warnings").innerHTML = "";
  for (const w of job.warnings || []) {
    const li = document.createElement("li");
    li.textContent = w;
    $("warnings").appendChild(li);
  }
  if (job.status === "done") {
    showResult(job);
    showHonesty(reportOf(job), job);
    listJobs();
  } else if (job.status === "failed" || job.status === "cancelled") {
    showMessage(job.message || job.status, "error");
    showHonesty(reportOf(job), job);
    listJobs();
  } else {
    if (job.message) showMessage(job.message, "info");
    state.pollTimer = setTimeout(poll, 400);
  }
}

function showResult(job) {
  const f = job.files || {};
  $("result").hidden = false;
  $("download-bvh").href = f["result.bvh"];
  $("download-bvh").setAttribute("download", `anyact-${job.id.slice(0, 8)}.bvh`);
  if (f["cue.npz"]) { $("download-cue").href = f["cue.npz"]; $("download-cue").hidden = false; }
  else $("download-cue").hidden = true;
  const r = job.result || {};
  setText("result-info", `${r.frames} frames at ${r.fps} fps (${r.seconds} s)`);
  const vid = $("preview-video"), img = $("preview-img");
  vid.hidden = true; img.hidden = true; setText("preview-note", "");
  const pv = f["preview.mp4"] || f["preview.avi"];
  if (f["preview.gif"]) {
    img.hidden = false;
    img.src = f["preview.gif"];
  } else if (pv) {
    vid.hidden = false;
    vid.onerror = () => {
      vid.hidden = true;
      $("preview-note").innerHTML = "";
      const a = document.createElement("a");
      a.href = pv; a.textContent = "Download the preview (this browser cannot play its codec)";
      $("preview-note").appendChild(a);
    };
    vid.src = pv;
    vid.play().catch(() => {});
  }
}

async function listJobs() {
  try {
    const r = await fetch("/jobs?limit=10");
    const body = await r.json();
    const ul = $("jobs-list");
    ul.innerHTML = "";
    for (const j of body.jobs) {
      const li = document.createElement("li");
      const a = document.createElement("a");
      a.href = "#";
      a.textContent = `${j.id.slice(0, 8)} ${j.status}${j.text ? ": " + j.text : ""}`;
      a.addEventListener("click", (ev) => { ev.preventDefault(); state.job = j.id; setText("job-id", j.id); poll(); });
      li.appendChild(a);
      ul.appendChild(li);
    }
  } catch (e) { /* the list is a convenience */ }
}

// ---- wiring ----------------------------------------------------------------------------
function init() {
  $("video-file").addEventListener("change", onVideoChosen);
  $("cue-file").addEventListener("change", () => {
    if ($("cue-file").files[0]) {
      $("video-file").value = ""; state.file = null; state.info = null; state.points = {};
      $("stage").hidden = true; $("scrub").hidden = true; $("keypoint-section").hidden = true;
      clearHonesty();
    }
  });
  $("video").addEventListener("error", onVideoError);
  $("frame").addEventListener("input", () => seekTo(Number($("frame").value)));
  $("prev-frame").addEventListener("click", () => seekTo(state.frame - 1));
  $("next-frame").addEventListener("click", () => seekTo(state.frame + 1));
  const c = $("overlay");
  c.addEventListener("pointerdown", onPointerDown);
  c.addEventListener("pointermove", onPointerMove);
  c.addEventListener("pointerup", onPointerUp);
  c.addEventListener("pointercancel", onPointerUp);
  window.addEventListener("resize", () => { if (state.info) layoutOverlay(); });
  $("clear-frame").addEventListener("click", () => { delete state.points[state.frame]; renderPoints(); });
  $("clear-all").addEventListener("click", () => { state.points = {}; renderPoints(); });
  $("submit").addEventListener("click", submit);
  $("rerun").addEventListener("click", submit);
  renderLegend();
  checkHealth();
  listJobs();
  setInterval(checkHealth, 5000);
}

document.addEventListener("DOMContentLoaded", init);
