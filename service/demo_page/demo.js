// The demo page: pick a model and a sequence, play it keyframe by keyframe
// over the service's WebSocket stream, and show what both heads answer.
//
// One WebSocket connection is one sequence (TEAM.md's protocol): each
// keyframe goes out as one text message and comes back as one step reply
// {model, version, step, recognition, prediction, state}. Replies are kept
// per keyframe, so stepping back or scrubbing over what was played costs
// nothing; going forward sends the keyframes not yet sent. A lost connection
// reconnects and resumes from the last reply's state token.

import { drawKeyframe, layoutSequence, PALETTE } from "./graph.js";
import { validateSequence } from "./validate.js";

const $ = (id) => document.getElementById(id);
const BASE_DELAY_MS = 900; // one keyframe a 0.9 s at 1x
const MAX_FILE_BYTES = 8 << 20;
const ICON_PLAY = '<svg viewBox="0 0 16 16" aria-hidden="true"><path d="M4 2v12l10-6z"/></svg>';
const ICON_PAUSE = '<svg viewBox="0 0 16 16" aria-hidden="true"><path d="M3 2h3.5v12H3zM9.5 2H13v12H9.5z"/></svg>';

const S = {
  models: [],
  model: null, // ModelInfo of the chosen model
  selector: "", // "", "version=N" or "alias=A"
  seq: null, // {name, keyframes, source}
  layout: new Map(),
  results: [], // results[t]: the step reply after keyframe t
  cursor: -1, // the keyframe shown
  playing: false,
  timer: null,
  speed: 1,
  ws: null,
  open: false,
  sent: 0, // keyframes sent on this sequence (the next one to send)
  pending: [], // keyframe indices sent, awaiting their reply, in order
  resuming: false,
  retries: 0,
  reconnectTimer: null,
  session: 0, // bumped when the sequence or model changes: stale replies are dropped
};

// ---------------------------------------------------------------- messages

let messageTimer = null;

function showMessage(text, kind = "error") {
  const box = $("message");
  box.textContent = text;
  box.className = `message ${kind}`;
  box.setAttribute("role", kind === "error" ? "alert" : "status");
  box.hidden = !text;
  clearTimeout(messageTimer);
  if (kind === "info") messageTimer = setTimeout(() => showMessage(""), 6000);
}

function setConn(state, text) {
  $("conn").dataset.state = state;
  $("conn-text").textContent = text;
}

// ---------------------------------------------------------------- API

async function getJSON(url) {
  const response = await fetch(url, { headers: { accept: "application/json" } });
  const body = await response.json().catch(() => null);
  if (!response.ok) {
    const why = body?.error ?? `${response.status} ${response.statusText}`;
    throw new Error(`${url}: ${why}`);
  }
  return body;
}

async function loadModels() {
  const select = $("model");
  try {
    const { models } = await getJSON("/v1/models");
    S.models = models;
    select.replaceChildren(...models.map((m) => new Option(
      `${m.name}${m.ready ? "" : " (loading)"}`, m.name)));
    select.disabled = models.length === 0;
    if (!models.length) {
      select.append(new Option("No model in the store"));
      showMessage("The service serves no model yet: publish one with gnet train --publish.");
      return;
    }
    const wanted = new URLSearchParams(location.search).get("model");
    const pick = models.find((m) => m.name === wanted) ??
      models.find((m) => m.name === "maniac") ?? models[0];
    select.value = pick.name;
    chooseModel(pick.name);
  } catch (error) {
    select.replaceChildren(new Option("Unavailable"));
    showMessage(`Could not list the models (${error.message}). Is the service up?`);
  }
}

function chooseModel(name) {
  S.model = S.models.find((m) => m.name === name) ?? null;
  const select = $("version");
  const m = S.model;
  if (!m) return;
  const options = [new Option(`default (serving v${m.serving ?? "–"})`, "")];
  for (const [alias, v] of Object.entries(m.aliases)) {
    options.push(new Option(`alias ${alias} → v${v}`, `alias=${alias}`));
  }
  for (const v of [...m.versions].reverse()) {
    const family = v.family && v.family !== "gnet" ? `, ${v.family}` : "";
    options.push(new Option(`version ${v.version}${family}${v.loaded ? "" : " (loads on use)"}`,
      `version=${v.version}`));
  }
  select.replaceChildren(...options);
  select.disabled = false;
  S.selector = "";
  renderStore();
  restartStream();
}

// The version the chosen selector answers with, for its input spec and classes.
function chosenVersion() {
  const m = S.model;
  if (!m) return null;
  let v = m.serving;
  if (S.selector.startsWith("version=")) v = Number(S.selector.slice(8));
  if (S.selector.startsWith("alias=")) {
    const alias = S.selector.slice(6);
    v = alias === "latest" ? m.versions.at(-1)?.version : m.aliases[alias];
  }
  return m.versions.find((x) => x.version === v) ?? m.versions.at(-1) ?? null;
}

function spec() {
  return chosenVersion()?.input_spec ?? S.model?.input_spec ?? null;
}

// ---------------------------------------------------------------- sequences

async function loadExamples() {
  const select = $("example");
  try {
    const { examples, images } = await getJSON("/demo/examples");
    S.images = new Set(images);
    if (!examples.length) {
      select.replaceChildren(new Option("No examples (GNET_DEMO_EXAMPLES unset)", ""));
      return;
    }
    const groups = new Map();
    for (const e of examples) {
      const split = e.split ?? "other";
      if (!groups.has(split)) groups.set(split, []);
      groups.get(split).push(e);
    }
    const order = ["test", "validation", "training", "other"];
    const children = [new Option("Choose an example…", "")];
    for (const split of [...groups.keys()].sort((a, b) => order.indexOf(a) - order.indexOf(b))) {
      const group = document.createElement("optgroup");
      group.label = `${split} split`;
      for (const e of groups.get(split)) {
        const what = e.action ? `${e.action.replaceAll("_", " ")}, ` : "";
        group.append(new Option(`${e.name} — ${what}${e.keyframes} keyframes`, e.name));
      }
      children.push(group);
    }
    select.replaceChildren(...children);
    select.disabled = false;
    const wanted = new URLSearchParams(location.search).get("example");
    const first = examples.find((e) => e.name === wanted) ??
      examples.find((e) => e.split === "test") ?? examples[0];
    select.value = first.name;
    await openExample(first.name);
  } catch (error) {
    select.replaceChildren(new Option("Examples unavailable", ""));
    showMessage(`Could not list the examples (${error.message}).`);
  }
}

async function openExample(name) {
  if (!name) return;
  try {
    const response = await fetch(`/demo/examples/${encodeURIComponent(name)}`);
    if (!response.ok) throw new Error(`${response.status} ${response.statusText}`);
    useSequence(await response.text(), `example ${name}`, name);
  } catch (error) {
    showMessage(`Could not open the example ${name}: ${error.message}`);
  }
}

function openFile(file) {
  if (!file) return;
  if (file.size > MAX_FILE_BYTES) {
    showMessage(`The file ${file.name} is ${(file.size / 1e6).toFixed(1)} MB; at most 8 MB.`);
    return;
  }
  const reader = new FileReader();
  reader.onload = () => {
    $("example").value = "";
    useSequence(String(reader.result), `file ${file.name}`, file.name.replace(/\.json$/i, ""));
  };
  reader.onerror = () => showMessage(`The file ${file.name} could not be read.`);
  reader.readAsText(file);
}

// Parse and check a sequence; on a problem, say which field and keep what plays.
function useSequence(text, what, name) {
  let seq;
  try {
    seq = validateSequence(text, spec());
  } catch (error) {
    showMessage(`The ${what} is not a sequence the model can read: ${error.message}`);
    document.body.dataset.fileError = error.field ?? "file";
    return;
  }
  delete document.body.dataset.fileError;
  showMessage("");
  pause();
  S.seq = { name, keyframes: seq.keyframes, source: seq.source ?? null };
  relayout();
  const src = S.seq.source;
  const truth = src?.action;
  $("truth").textContent = truth
    ? `True action: ${truth.replaceAll("_", " ")} (${src.demo ?? name}${src.split ? `, ${src.split} split` : ""})`
    : `${name}: the file names no action`;
  renderTimelineLegend();
  const scrub = $("scrubber");
  scrub.max = String(seq.keyframes.length - 1);
  scrub.disabled = false;
  restartStream();
}

// The layout fills the drawing's current box: recomputed when its shape changes.
// Drawing units: a narrow drawing (a phone) gets fewer, so labels stay legible.
const drawingWidth = (px) => (px > 0 && px < 400 ? 420 : 640);

function relayout() {
  const box = $("graph").getBoundingClientRect();
  const ratio = box.width > 0 && box.height > 0 ? box.height / box.width : 440 / 640;
  const width = drawingWidth(box.width);
  const height = Math.round(width * Math.min(Math.max(ratio, 0.45), 1.3));
  S.layout = layoutSequence(S.seq.keyframes, spec()?.relations, height, width);
}

function onResize() {
  if (!S.seq) return;
  const box = $("graph").getBoundingClientRect();
  if (!box.width) return;
  const width = drawingWidth(box.width);
  const height = width * (box.height / box.width);
  if (width !== S.layout.width || Math.abs(height - (S.layout.height ?? 440)) / height > 0.12) {
    relayout();
    if (S.cursor >= 0) goTo(S.cursor);
  }
}

// ---------------------------------------------------------------- the stream

function streamUrl() {
  const scheme = location.protocol === "https:" ? "wss" : "ws";
  const query = S.selector ? `?${S.selector}` : "";
  return `${scheme}://${location.host}/v1/models/${encodeURIComponent(S.model.name)}/stream${query}`;
}

// A new sequence, model or version: forget every reply and start over.
function restartStream() {
  S.session += 1;
  S.results = [];
  closeSocket();
  S.sent = 0;
  S.pending = [];
  for (const head of ["recognition", "prediction"]) {
    // one empty slot per keyframe; a slot becomes a mark when its answer comes
    $(`tl-${head}`).replaceChildren(...(S.seq?.keyframes ?? []).map((_, t) => {
      const li = document.createElement("li");
      li.className = "slot";
      li.dataset.index = String(t);
      return li;
    }));
  }
  renderHeads(null);
  if (!S.seq || !S.model) return;
  connect();
  goTo(0);
}

function closeSocket() {
  clearTimeout(S.reconnectTimer);
  if (S.ws) {
    S.ws.intended = true;
    S.ws.close(1000);
  }
  S.ws = null;
  S.open = false;
}

function connect() {
  const session = S.session;
  const ws = new WebSocket(streamUrl());
  S.ws = ws;
  setConn("connecting", S.retries ? "Reconnecting…" : "Connecting…");
  ws.onopen = () => {
    if (session !== S.session || ws !== S.ws) return;
    S.open = true;
    S.retries = 0;
    const last = lastResult();
    if (last >= 0) {
      // Resume the sequence where the last reply left it.
      ws.send(JSON.stringify({ control: "resume", state: S.results[last].state }));
      S.resuming = true;
      S.sent = last + 1;
    } else {
      S.sent = 0;
    }
    S.pending = [];
    setConn("open", `Connected · ${S.model.name}`);
    if (document.body.dataset.lost) {
      showMessage("Connection restored; playing on from the last keyframe.", "info");
      delete document.body.dataset.lost;
    }
    pump();
  };
  ws.onmessage = (event) => {
    if (session !== S.session || ws !== S.ws) return;
    onReply(event.data);
  };
  ws.onclose = (event) => {
    if (ws.intended || session !== S.session || ws !== S.ws) return;
    S.open = false;
    S.ws = null;
    S.retries += 1;
    const wait = Math.min(500 * 2 ** (S.retries - 1), 8000);
    const why = event.reason ? `: ${event.reason}` : "";
    setConn("lost", `Connection lost, reconnecting in ${(wait / 1000).toFixed(1)} s`);
    showMessage(`Lost the connection to the service (code ${event.code}${why}); reconnecting…`);
    document.body.dataset.lost = "1";
    S.reconnectTimer = setTimeout(() => {
      if (session === S.session) connect();
    }, wait);
  };
}

// Send every keyframe up to the shown one that has not gone out yet.
function pump() {
  if (!S.open || !S.seq) return;
  while (S.sent <= S.cursor && S.sent < S.seq.keyframes.length) {
    const t = S.sent;
    if (S.results[t]) {
      S.sent += 1;
      continue;
    }
    S.ws.send(JSON.stringify(S.seq.keyframes[t]));
    S.pending.push(t);
    S.sent += 1;
  }
}

function lastResult() {
  let t = -1;
  while (S.results[t + 1]) t += 1;
  return t;
}

function onReply(data) {
  let reply;
  try {
    reply = JSON.parse(data);
  } catch {
    showMessage("The service sent a reply that is not JSON.");
    return;
  }
  if (S.resuming && !("recognition" in reply) && !("error" in reply)) {
    S.resuming = false; // the acknowledgement of the resume message
    return;
  }
  if (reply.error !== undefined) {
    if (S.resuming) {
      // The token was refused (e.g. the service restarted with a new key):
      // replay the sequence from its first keyframe instead.
      S.resuming = false;
      S.results = [];
      reconnectFrom();
      return;
    }
    const t = S.pending.shift();
    if (reply.detail?.code === "sequence_unknown" && t !== undefined) {
      // The service forgot the sequence (idle too long, or restarted): resume it.
      S.results.length = t;
      reconnectFrom();
      return;
    }
    const field = reply.detail?.field ?? "";
    const inKeyframe = t !== undefined && (!field || /^(nodes|edges)\b/.test(field));
    const where = inKeyframe ? `keyframes[${t}]${field ? `.${field}` : ""}: ` : field ? `${field}: ` : "";
    showMessage(`The service refused keyframe ${t ?? "?"}: ${where}${reply.error}`);
    pause();
    // Later replies were computed without this keyframe: drop them, resume before it.
    if (t !== undefined) {
      S.results.length = t;
      S.cursor = Math.min(S.cursor, t);
      reconnectFrom();
    }
    return;
  }
  S.resuming = false;
  const t = S.pending.shift();
  if (t === undefined) return;
  S.results[t] = reply;
  addMark(t, reply);
  if (t === S.cursor) showResult();
}

function reconnectFrom() {
  closeSocket();
  S.session += 1;
  connect();
}

// ---------------------------------------------------------------- playing

function goTo(t) {
  if (!S.seq) return;
  const n = S.seq.keyframes.length;
  S.cursor = Math.max(0, Math.min(n - 1, t));
  const kf = S.seq.keyframes[S.cursor];
  const prev = S.cursor > 0 ? S.seq.keyframes[S.cursor - 1] : null;
  const s = spec();
  const drawn = drawKeyframe($("graph"), kf, prev, S.layout, {
    relations: s?.relations, labels: s?.object_labels ?? [],
  });
  renderChanges(drawn, S.cursor === 0);
  $("scrubber").value = String(S.cursor);
  $("counter").textContent = `${S.cursor + 1} / ${n}`;
  $("scene-sub").textContent =
    `Keyframe ${S.cursor + 1} of ${n} · ${kf.nodes?.length ?? 0} objects · ${drawn.contacts} contacts`;
  showImage();
  highlightMark();
  pump();
  showResult();
}

const CHANGE_WORDS = {
  begins: "contact begins", ends: "contact ends", appears: "appears", leaves: "leaves",
};

function renderChanges(drawn, first) {
  const list = $("changes");
  if (!drawn.changes.length) {
    const li = document.createElement("li");
    li.className = "sub";
    li.textContent = first ? "The first keyframe: every contact shown is where it starts." : "No contact begins or ends.";
    list.replaceChildren(li);
    return;
  }
  list.replaceChildren(...drawn.changes.map((c) => {
    const li = document.createElement("li");
    li.className = `change ${c.kind}`;
    const tag = document.createElement("span");
    tag.className = "tag";
    tag.textContent = CHANGE_WORDS[c.kind];
    li.append(tag, ` ${c.text}`);
    return li;
  }));
}

function showResult() {
  const reply = S.results[S.cursor];
  renderHeads(reply ?? null);
  document.body.dataset.shown = reply ? String(S.cursor) : "";
  if (reply && S.playing) {
    clearTimeout(S.timer);
    S.timer = setTimeout(advance, BASE_DELAY_MS / S.speed);
  }
}

function advance() {
  if (!S.seq) return;
  if (S.cursor >= S.seq.keyframes.length - 1) {
    pause();
    return;
  }
  goTo(S.cursor + 1);
}

function play() {
  if (!S.seq) return;
  if (S.cursor >= S.seq.keyframes.length - 1) goTo(0);
  S.playing = true;
  $("play").innerHTML = ICON_PAUSE;
  $("play").setAttribute("aria-label", "Pause");
  document.body.dataset.playing = "1";
  showResult();
}

function pause() {
  S.playing = false;
  clearTimeout(S.timer);
  $("play").innerHTML = ICON_PLAY;
  $("play").setAttribute("aria-label", "Play");
  delete document.body.dataset.playing;
}

function setSpeed(value) {
  const speeds = [...$("speed").options].map((o) => Number(o.value));
  S.speed = speeds.includes(value) ? value : 1;
  $("speed").value = String(S.speed);
}

// ---------------------------------------------------------------- drawing

function actionColour(label) {
  const classes = chosenVersion()?.classes?.recognition ?? [];
  const i = classes.indexOf(label);
  return PALETTE[(i < 0 ? 0 : i) % PALETTE.length];
}

function renderHeads(reply) {
  for (const [head, prefix] of [["recognition", "rec"], ["prediction", "pred"]]) {
    const result = reply?.[head];
    const bars = $(`${prefix}-bars`);
    const classes = chosenVersion()?.classes?.[head] ?? [];
    $(`head-${head}`).classList.toggle("absent", reply !== null && !result);
    if (!result) {
      $(`${prefix}-top`).textContent = reply ? "no such head in this model" : "–";
      $(`${prefix}-top-p`).textContent = "";
      bars.replaceChildren(...classes.map((c) => bar(c, null, false)));
      continue;
    }
    const names = classes.length ? classes : Object.keys(result.probabilities);
    $(`${prefix}-top`).textContent = result.label;
    $(`${prefix}-top`).style.setProperty("--c", actionColour(result.label));
    const p = result.probabilities[result.label];
    $(`${prefix}-top-p`).textContent = `${(100 * p).toFixed(1)} %`;
    bars.replaceChildren(...names.map((c) => bar(c, result.probabilities[c], c === result.label)));
  }
}

function bar(name, p, top) {
  const li = document.createElement("li");
  li.className = top ? "top" : "";
  const pct = p === null || p === undefined ? null : 100 * p;
  li.innerHTML = '<span class="name"></span><span class="track"><span class="fill"></span></span><span class="pct"></span>';
  li.querySelector(".name").textContent = name.replaceAll("_", " ");
  const fill = li.querySelector(".fill");
  fill.style.width = `${pct ?? 0}%`;
  fill.style.background = actionColour(name);
  li.querySelector(".pct").textContent = pct === null ? "" : `${pct.toFixed(1)}`;
  return li;
}

function addMark(t, reply) {
  const truth = S.seq?.source?.action ?? null;
  for (const head of ["recognition", "prediction"]) {
    const row = $(`tl-${head}`);
    const result = reply[head];
    let li = row.querySelector(`[data-index="${t}"]`);
    if (!li) {
      li = document.createElement("li");
      li.dataset.index = String(t);
      const after = [...row.children].find((c) => Number(c.dataset.index) > t);
      row.insertBefore(li, after ?? null);
    }
    li.dataset.label = result?.label ?? "";
    const verdict = !result ? "none" : truth === null ? "unknown" : result.label === truth ? "right" : "wrong";
    li.className = `mark ${verdict}`;
    if (verdict === "unknown") li.style.background = actionColour(result.label);
    const p = result ? ` ${(100 * result.probabilities[result.label]).toFixed(0)} %` : "";
    li.title = `Keyframe ${t + 1}: ${result ? result.label + p : "no prediction head"}` +
      (verdict === "right" ? " (right)" : verdict === "wrong" ? " (wrong)" : "");
    li.setAttribute("aria-label", li.title);
  }
  highlightMark();
}

function highlightMark() {
  for (const row of [$("tl-recognition"), $("tl-prediction")]) {
    for (const li of row.querySelectorAll(".current")) li.classList.remove("current");
    row.querySelector(`[data-index="${S.cursor}"]`)?.classList.add("current");
  }
}

function renderTimelineLegend() {
  const truth = S.seq?.source?.action;
  const legend = $("tl-legend");
  legend.replaceChildren();
  if (!truth) return;
  for (const [cls, text] of [["right", `${truth.replaceAll("_", " ")} (right)`], ["wrong", "another action (wrong)"]]) {
    const li = document.createElement("li");
    li.innerHTML = `<span class="swatch ${cls}" aria-hidden="true"></span>`;
    li.append(text);
    legend.append(li);
  }
}

function showImage() {
  const src = S.seq?.source;
  const ids = src?.keyframe_ids;
  const figure = $("frame");
  if (!src?.demo || !ids || !S.images?.has(src.demo)) {
    figure.hidden = true;
    return;
  }
  const id = ids[S.cursor];
  const img = $("frame-img");
  img.src = `/demo/images/${encodeURIComponent(src.demo)}/${id}.png`;
  img.alt = `Recorded keyframe ${id} of ${src.demo} (segment numbers are the node ids)`;
  $("frame-cap").textContent = `${src.demo} · keyframe ${id}`;
  figure.hidden = false;
  const next = ids[S.cursor + 1];
  if (next !== undefined) new Image().src = `/demo/images/${encodeURIComponent(src.demo)}/${next}.png`;
}

async function renderStore() {
  const m = S.model;
  if (!m) return;
  $("store-sub").textContent = `${m.name}: ${m.versions.length} version${m.versions.length === 1 ? "" : "s"}, serving v${m.serving ?? "–"}`;
  const rows = [...m.versions].reverse().map((v) => {
    const tr = document.createElement("tr");
    if (v.version === m.serving) tr.className = "serving";
    const test = v.metrics?.test ?? {};
    const fmt = (h) => (h ? ["window", "balanced", "demo"].map((k) => pct(h[k])).join(" · ") : "–");
    const cells = [
      `v${v.version}${v.version === m.serving ? " (serving)" : ""}`,
      v.family ?? "gnet",
      v.aliases.join(", ") || "–",
      new Date(v.created_at).toLocaleString(),
      v.git_commit ? v.git_commit.slice(0, 10) : "–",
      fmt(test.recognition),
      fmt(test.prediction),
      v.loaded ? "yes" : "no",
    ];
    for (const [i, text] of cells.entries()) {
      const cell = document.createElement(i === 0 ? "th" : "td");
      if (i === 0) cell.scope = "row";
      cell.textContent = text;
      tr.append(cell);
    }
    return tr;
  });
  $("versions").tBodies[0].replaceChildren(...rows);
  const list = $("history");
  try {
    const { changes } = await getJSON(`/v1/models/${encodeURIComponent(m.name)}/history`);
    list.replaceChildren(...[...changes].reverse().map((c) => {
      const li = document.createElement("li");
      const from = c.from === null ? "unset" : `v${c.from}`;
      const to = c.to === null ? "removed" : `v${c.to}`;
      const time = document.createElement("time");
      time.dateTime = c.time;
      time.textContent = new Date(c.time).toLocaleString();
      li.append(time, ` ${c.alias}: ${from} → ${to} `);
      const who = document.createElement("span");
      who.className = "sub";
      who.textContent = `by ${c.who}`;
      li.append(who);
      return li;
    }));
    if (!changes.length) list.replaceChildren(Object.assign(document.createElement("li"), { textContent: "No alias was ever set." }));
  } catch (error) {
    list.replaceChildren(Object.assign(document.createElement("li"), { textContent: `History unavailable: ${error.message}` }));
  }
}

const pct = (x) => (typeof x === "number" ? `${(100 * x).toFixed(1)}` : "–");

// ---------------------------------------------------------------- wiring

function wire() {
  let resizeTimer = null;
  window.addEventListener("resize", () => {
    clearTimeout(resizeTimer);
    resizeTimer = setTimeout(onResize, 150);
  });
  $("model").addEventListener("change", (e) => chooseModel(e.target.value));
  $("version").addEventListener("change", (e) => {
    S.selector = e.target.value;
    if (S.seq) relayout();
    restartStream();
  });
  $("example").addEventListener("change", (e) => openExample(e.target.value));
  $("file").addEventListener("change", (e) => openFile(e.target.files[0]));
  $("play").addEventListener("click", () => (S.playing ? pause() : play()));
  $("step").addEventListener("click", () => { pause(); goTo(S.cursor + 1); });
  $("back").addEventListener("click", () => { pause(); goTo(S.cursor - 1); });
  $("first").addEventListener("click", () => { pause(); goTo(0); });
  $("scrubber").addEventListener("input", (e) => { pause(); goTo(Number(e.target.value)); });
  $("speed").addEventListener("change", (e) => setSpeed(Number(e.target.value)));
  const drop = document.querySelector(".pick");
  drop.addEventListener("dragover", (e) => { e.preventDefault(); drop.classList.add("dragging"); });
  drop.addEventListener("dragleave", () => drop.classList.remove("dragging"));
  drop.addEventListener("drop", (e) => {
    e.preventDefault();
    drop.classList.remove("dragging");
    openFile(e.dataTransfer?.files?.[0]);
  });
  for (const row of [$("tl-recognition"), $("tl-prediction")]) {
    row.addEventListener("click", (e) => {
      const li = e.target.closest("[data-index]");
      if (li) { pause(); goTo(Number(li.dataset.index)); }
    });
  }
  document.addEventListener("keydown", (e) => {
    const tag = e.target.tagName;
    if (e.altKey || e.ctrlKey || e.metaKey || tag === "SELECT" || tag === "TEXTAREA" ||
        (tag === "INPUT" && e.target.type !== "range") || !S.seq) return;
    const speeds = [...$("speed").options].map((o) => Number(o.value));
    const i = speeds.indexOf(S.speed);
    const keys = {
      " ": () => (S.playing ? pause() : play()),
      k: () => (S.playing ? pause() : play()),
      ArrowRight: () => { pause(); goTo(S.cursor + 1); },
      ArrowLeft: () => { pause(); goTo(S.cursor - 1); },
      Home: () => { pause(); goTo(0); },
      End: () => { pause(); goTo(S.seq.keyframes.length - 1); },
      "+": () => setSpeed(speeds[Math.min(i + 1, speeds.length - 1)]),
      "-": () => setSpeed(speeds[Math.max(i - 1, 0)]),
    };
    if (tag === "BUTTON" && e.key === " ") return; // the button's own activation
    const action = keys[e.key];
    if (action) {
      e.preventDefault();
      action();
    }
  });
}

// For the browser test and the curious: the state, and a way to cut the line.
window.gnetDemo = {
  state: S,
  dropConnection: () => S.ws?.close(4000, "dropped by hand"),
};

// The store view follows promotions and new versions (the listing is cheap).
async function refreshStore() {
  if (!S.model || document.hidden) return;
  try {
    const fresh = await getJSON(`/v1/models/${encodeURIComponent(S.model.name)}`);
    const i = S.models.findIndex((m) => m.name === fresh.name);
    if (i >= 0) S.models[i] = fresh;
    if (S.model.name === fresh.name) {
      S.model = fresh;
      renderStore();
    }
  } catch {
    // the connection indicator and the stream say when the service is away
  }
}

wire();
setInterval(refreshStore, 15000);
await loadModels();
await loadExamples();
