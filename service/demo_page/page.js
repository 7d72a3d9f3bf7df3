// What every part of the demo page shares: the page's state, its element
// look-up, the message and connection indicators, and the JSON fetch.

export const $ = (id) => document.getElementById(id);
export const BASE_DELAY_MS = 900; // one keyframe a 0.9 s at 1x
export const MAX_FILE_BYTES = 8 << 20;
export const ICON_PLAY = '<svg viewBox="0 0 16 16" aria-hidden="true"><path d="M4 2v12l10-6z"/></svg>';
export const ICON_PAUSE = '<svg viewBox="0 0 16 16" aria-hidden="true"><path d="M3 2h3.5v12H3zM9.5 2H13v12H9.5z"/></svg>';

export const S = {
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

export function showMessage(text, kind = "error") {
  const box = $("message");
  box.textContent = text;
  box.className = `message ${kind}`;
  box.setAttribute("role", kind === "error" ? "alert" : "status");
  box.hidden = !text;
  clearTimeout(messageTimer);
  if (kind === "info") messageTimer = setTimeout(() => showMessage(""), 6000);
}

export function setConn(state, text) {
  $("conn").dataset.state = state;
  $("conn-text").textContent = text;
}

// ---------------------------------------------------------------- API

export async function getJSON(url) {
  const response = await fetch(url, { headers: { accept: "application/json" } });
  const body = await response.json().catch(() => null);
  if (!response.ok) {
    const why = body?.error ?? `${response.status} ${response.statusText}`;
    throw new Error(`${url}: ${why}`);
  }
  return body;
}

// The version the chosen selector answers with, for its input spec and classes.
export function chosenVersion() {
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

export function spec() {
  return chosenVersion()?.input_spec ?? S.model?.input_spec ?? null;
}

export const pct = (x) => (typeof x === "number" ? `${(100 * x).toFixed(1)}` : "–");
