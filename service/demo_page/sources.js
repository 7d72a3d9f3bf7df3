// Choosing what plays: the served models and their versions, the examples,
// a file of one's own (checked field by field before it plays).

import { renderTimelineLegend } from "./answers.js";
import { $, S, MAX_FILE_BYTES, getJSON, showMessage, spec } from "./page.js";
import { renderStore } from "./store_view.js";
import { validateSequence } from "./validate.js";

// The player's actions, handed in by demo.js (bindPlayer) rather than imported from it, so
// the page's modules import one another without a cycle.
let player = { restartStream() {}, relayout() {}, pause() {} };
export function bindPlayer(actions) {
  player = actions;
}

export async function loadModels() {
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

export function chooseModel(name) {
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
  player.restartStream();
}

// ---------------------------------------------------------------- sequences

export async function loadExamples() {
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

export async function openExample(name) {
  if (!name) return;
  try {
    const response = await fetch(`/demo/examples/${encodeURIComponent(name)}`);
    if (!response.ok) throw new Error(`${response.status} ${response.statusText}`);
    useSequence(await response.text(), `example ${name}`, name);
  } catch (error) {
    showMessage(`Could not open the example ${name}: ${error.message}`);
  }
}

export function openFile(file) {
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
export function useSequence(text, what, name) {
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
  player.pause();
  S.seq = { name, keyframes: seq.keyframes, source: seq.source ?? null };
  player.relayout();
  const src = S.seq.source;
  const truth = src?.action;
  const actions = src?.segments?.map((s) => s.action.replaceAll("_", " "));
  $("truth").textContent = actions
    ? `True actions: ${actions.join(" → ")} (${src.demo ?? name}, a stream of ${actions.length})`
    : truth
      ? `True action: ${truth.replaceAll("_", " ")} (${src.demo ?? name}${src.split ? `, ${src.split} split` : ""})`
      : `${name}: the file names no action`;
  renderTimelineLegend();
  const scrub = $("scrubber");
  scrub.max = String(seq.keyframes.length - 1);
  scrub.disabled = false;
  player.restartStream();
}
