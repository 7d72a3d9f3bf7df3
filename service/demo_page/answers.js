// What the model says, drawn: both heads' bars, the timeline of the top class
// after every keyframe, the segments of a model that answers in segments, and the
// recorded image of the keyframe shown.

import { PALETTE } from "./graph.js";
import { $, S, chosenVersion } from "./page.js";

export function actionColour(label) {
  const classes = chosenVersion()?.classes?.recognition ?? [];
  const i = classes.indexOf(label);
  return PALETTE[(i < 0 ? 0 : i) % PALETTE.length];
}

export function renderHeads(reply) {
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

// A segments model's answer in words: "PUT ON TOP since keyframe 43 · CUTTING ended at 42".
export function renderSegmentNow(reply) {
  const line = $("segment-now");
  const segment = reply?.segment;
  line.hidden = !segment;
  if (!segment) return;
  const name = (action) => action.replaceAll("_", " ");
  let text = `${name(segment.action)} since keyframe ${segment.since + 1}`;
  if (segment.ended) {
    const e = segment.ended;
    text += ` · ${name(e.action)} ended at keyframe ${e.end + 1} (began at ${e.start + 1})`;
  }
  line.textContent = text;
}

// The segments row as the model places them after the keyframe shown: every reply up to
// it paints its segment since where it began, and the one it says ended, so a boundary
// found late moves back to where the model says it was.
export function renderSegments() {
  const row = $("tl-segments-row");
  const replies = S.results.slice(0, S.cursor + 1);
  const segmented = S.results.some((r) => r?.segment);
  row.hidden = !segmented;
  if (!segmented) return;
  const painted = new Array(S.seq?.keyframes?.length ?? 0).fill(null);
  const paint = (action, from, to) => {
    for (let k = from; k <= to && k < painted.length; k += 1) painted[k] = action;
  };
  replies.forEach((reply, t) => {
    const segment = reply?.segment;
    if (!segment) return;
    if (segment.ended) paint(segment.ended.action, segment.ended.start, segment.ended.end);
    paint(segment.action, segment.since, t);
  });
  $("tl-segments").replaceChildren(...painted.map((action, t) => {
    const li = document.createElement("li");
    li.dataset.index = String(t);
    li.dataset.label = action ?? "";
    const starts = action !== null && (t === 0 || painted[t - 1] !== action);
    li.className = action === null ? "slot" : `mark segment${starts ? " starts" : ""}`;
    if (action !== null) li.style.background = actionColour(action);
    li.title = `Keyframe ${t + 1}: ${action ?? "not answered yet"}${starts ? " (segment begins)" : ""}`;
    li.setAttribute("aria-label", li.title);
    return li;
  }));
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

// The true action at keyframe t: its segment's, in a stream of several actions.
export function truthAt(t) {
  const source = S.seq?.source;
  const segment = source?.segments?.find((s) => s.start <= t && t < s.end);
  return segment?.action ?? source?.action ?? null;
}

// The true row of the timeline: one coloured slot per keyframe, by its segment's action.
export function renderTruth() {
  const row = $("tl-truth-row");
  const segments = S.seq?.source?.segments;
  row.hidden = !segments;
  if (!segments) return;
  $("tl-truth").replaceChildren(...(S.seq?.keyframes ?? []).map((_, t) => {
    const li = document.createElement("li");
    const action = truthAt(t);
    li.className = "mark truth";
    li.dataset.index = String(t);
    li.style.background = actionColour(action);
    li.title = `Keyframe ${t + 1}: ${action ?? "no segment"} (true)`;
    li.setAttribute("aria-label", li.title);
    return li;
  }));
}

export function addMark(t, reply) {
  const truth = truthAt(t);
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

export function highlightMark() {
  for (const row of [$("tl-recognition"), $("tl-prediction")]) {
    for (const li of row.querySelectorAll(".current")) li.classList.remove("current");
    row.querySelector(`[data-index="${S.cursor}"]`)?.classList.add("current");
  }
}

export function renderTimelineLegend() {
  const segments = S.seq?.source?.segments;
  const truth = segments ? "the true action of that keyframe" : S.seq?.source?.action;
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

export function showImage() {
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
