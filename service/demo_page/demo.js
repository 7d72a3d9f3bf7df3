// The demo page: pick a model and a sequence, play it keyframe by keyframe
// over the service's WebSocket stream, and show what both heads answer. This
// module is the stream and the player; beside it: page.js (shared state and
// helpers), sources.js (models, examples, files), controls.js (buttons and
// keys), answers.js (bars, timeline, image), store_view.js, graph.js (the
// scene graph's drawing) and validate.js (a file's check).
//
// One WebSocket connection is one sequence (TEAM.md's protocol): each
// keyframe goes out as one text message and comes back as one step reply
// {model, version, step, recognition, prediction, state}. Replies are kept
// per keyframe, so stepping back or scrubbing over what was played costs
// nothing; going forward sends the keyframes not yet sent. A lost connection
// reconnects and resumes from the last reply's state token.

import {
  addMark, highlightMark, renderHeads, renderSegmentNow, renderSegments, renderTruth, showImage,
} from "./answers.js";
import { drawKeyframe, layoutSequence } from "./graph.js";
import { wire } from "./controls.js";
import { $, BASE_DELAY_MS, ICON_PAUSE, ICON_PLAY, S, setConn, showMessage, spec } from "./page.js";
import { bindPlayer, loadExamples, loadModels } from "./sources.js";
import { refreshStore } from "./store_view.js";

// The layout fills the drawing's current box: recomputed when its shape changes.
// Drawing units: a narrow drawing (a phone) gets fewer, so labels stay legible.
const drawingWidth = (px) => (px > 0 && px < 400 ? 420 : 640);

export function relayout() {
  const box = $("graph").getBoundingClientRect();
  const ratio = box.width > 0 && box.height > 0 ? box.height / box.width : 440 / 640;
  const width = drawingWidth(box.width);
  const height = Math.round(width * Math.min(Math.max(ratio, 0.45), 1.3));
  S.layout = layoutSequence(S.seq.keyframes, spec()?.relations, height, width);
}

export function onResize() {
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
export function restartStream() {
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
  renderSegmentNow(null);
  renderSegments();
  renderTruth();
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

export function goTo(t) {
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
  renderSegmentNow(reply ?? null);
  renderSegments();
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

export function play() {
  if (!S.seq) return;
  if (S.cursor >= S.seq.keyframes.length - 1) goTo(0);
  S.playing = true;
  $("play").innerHTML = ICON_PAUSE;
  $("play").setAttribute("aria-label", "Pause");
  document.body.dataset.playing = "1";
  showResult();
}

export function pause() {
  S.playing = false;
  clearTimeout(S.timer);
  $("play").innerHTML = ICON_PLAY;
  $("play").setAttribute("aria-label", "Play");
  delete document.body.dataset.playing;
}

export function setSpeed(value) {
  const speeds = [...$("speed").options].map((o) => Number(o.value));
  S.speed = speeds.includes(value) ? value : 1;
  $("speed").value = String(S.speed);
}

// For the browser test and the curious: the state, and a way to cut the line.
window.gnetDemo = {
  state: S,
  dropConnection: () => S.ws?.close(4000, "dropped by hand"),
};

bindPlayer({ restartStream, relayout, pause });
wire({ goTo, onResize, pause, play, relayout, restartStream, setSpeed });
setInterval(refreshStore, 15000);
await loadModels();
await loadExamples();
