// The store view: the chosen model's versions, aliases, test metrics and alias
// history, refreshed as promotions happen.

import { $, S, getJSON, pct } from "./page.js";

export async function renderStore() {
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

// The store view follows promotions and new versions (the listing is cheap).
export async function refreshStore() {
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

