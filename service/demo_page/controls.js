// The page's controls and keys: every button, selector, drop zone and shortcut
// wired to what it does.

import { $, S } from "./page.js";
import { chooseModel, openExample, openFile } from "./sources.js";

// The player's own actions come in as arguments (demo.js calls wire with them), so this
// module imports nothing back from demo.js: no import cycle between the page's modules.
export function wire({ goTo, onResize, pause, play, relayout, restartStream, setSpeed }) {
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
  for (const row of [$("tl-truth"), $("tl-recognition"), $("tl-prediction")]) {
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
