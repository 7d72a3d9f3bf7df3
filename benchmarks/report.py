"""The headline table: every criterion of the benchmark issue, from benchmarks/results/*.json.

Reads what the other scripts saved (a missing file shows as "not run"),
prints the table and writes it to ``benchmarks/results/summary.md``, which
the README's performance section reproduces.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from typing import Any

from benchmarks.common import RESULTS, table


def _load(name: str) -> dict[str, Any] | None:
    path = RESULTS / f"{name}.json"
    return json.loads(path.read_text()) if path.exists() else None


def _row(
    name: str, target: str, figure: Callable[[dict[str, Any]], tuple[str, bool | None]]
) -> list[str]:
    source = name.split(":")[0]
    data = _load(source)
    if data is None:
        return [target, "not run", "", source]
    text, met = figure(data)
    verdict = "—" if met is None else "met" if met else "**not met**"  # None: no threshold
    return [target, text, verdict, f"{source}.json"]


def _model_path(d: dict[str, Any]) -> tuple[str, bool]:
    """Against the paper's code path: PyG eager running the paper's network."""
    s = d["summary"]
    vs_paper = s["paper"]["eager_ms_per_window"] / s["served"]["service_ms_per_window"]
    text = (
        f"{vs_paper:.1f}× ({s['paper']['eager_ms_per_window']:.2f} ms PyG eager, paper network"
        f" → {s['served']['service_ms_per_window']:.2f} ms service path, served model)"
    )
    return text, vs_paper >= 8


def _same_network(d: dict[str, Any]) -> tuple[str, bool]:
    """The runtime alone: PyG eager and the service path on one and the same network."""
    s = d["summary"]
    served, paper = s["served"], s["paper"]
    text = (
        f"served model {served['speedup_per_window']:.1f}× ({served['eager_ms_per_window']:.2f}"
        f" → {served['service_ms_per_window']:.2f} ms); paper network "
        f"{paper['speedup_per_window']:.1f}× ({paper['eager_ms_per_window']:.2f} → "
        f"{paper['service_ms_per_window']:.2f} ms)"
    )
    return text, min(served["speedup_per_window"], paper["speedup_per_window"]) >= 8


def _http(d: dict[str, Any]) -> tuple[str, bool]:
    c8, runs = d["summary"]["c8"], d["runs"]
    errors = sum(r["errors"] for r in runs.values())
    text = (
        f"throughput {100 * c8['predict_over_echo_throughput']:.0f} % of echo "
        f"({runs['predict/c8']['requests_per_s']:.0f} vs {runs['echo/c8']['requests_per_s']:.0f}"
        f" req/s), p99 {c8['predict_p99_over_echo_p99']:.2f}× echo's "
        f"({runs['predict/c8']['p99_ms']:.0f} vs {runs['echo/c8']['p99_ms']:.0f} ms), "
        f"{errors} errors"
    )
    met = c8["predict_over_echo_throughput"] >= 0.5 and c8["predict_p99_over_echo_p99"] <= 2
    return text, met and errors == 0


def _batch(d: dict[str, Any]) -> tuple[str, bool]:
    model = _load("model_path")
    best = max(d["summary"][f"c{c}"]["batch_graphs_per_s"] for c in (1, 8, 32))
    if model is None:
        return f"{best:,.0f} graphs/s (model_path not run)", False
    s = model["summary"]["served"]
    pyg = max(s["pyg_batched_graphs_per_s_b16"], s["pyg_batched_graphs_per_s_b64"])
    return f"{best:,.0f} graphs/s over HTTP vs {pyg:,.0f} PyG batched in-process", best >= pyg


def _training(d: dict[str, Any]) -> tuple[str, bool]:
    acc, paper = d["default"]["test_window_accuracy"], d["paper_test_window_accuracy"]
    five = d["five_seed_test_window_accuracy"]
    ratio = d["default_over_paper_time"]
    text = (
        f"1/{1 / ratio:.0f} of the paper's time ({d['default']['wall_seconds']:.0f} s vs "
        f"{d['paper']['projected_seconds']:,.0f} s projected); test acc. rec/pred "
        f"{acc['recognition']:.1f}/{acc['prediction']:.1f} this run, "
        f"{five['recognition']:.1f}/{five['prediction']:.1f} over 5 seeds, paper "
        f"{paper['recognition']}/{paper['prediction']}"
    )
    met = ratio <= 1 / 20 and all(acc[h] >= paper[h] for h in paper)
    return text, met


def _ready(d: dict[str, Any]) -> tuple[str, bool]:
    ready = d["start_to_ready_s"]["median"]
    return f"{ready:.2f} s (median of {len(d['start_to_ready_s']['runs'])} starts)", ready <= 3


def _rss(d: dict[str, Any]) -> tuple[str, bool]:
    rss = d["rss_mib_after_requests"] * 1.048576  # MiB → MB
    text = f"{rss:.0f} MB after {d['requests']:,} requests ({d['errors']} errors)"
    return text, rss <= 300 and d["requests"] >= 10_000


def _soak(d: dict[str, Any]) -> tuple[str, bool]:
    errors = d["wrk_errors"] + d["server_error_log_lines"]
    text = (
        f"{100 * d['growth_from_baseline']:+.1f} % over {d['seconds'] / 60:.0f} min at c=16 "
        f"({d['rss_mib_baseline']:.0f} → {d['rss_mib_final']:.0f} MiB, {d['requests']:,} "
        f"requests, {errors} errors)"
    )
    return text, d["growth_from_baseline"] < 0.10 and errors == 0


def _image(d: dict[str, Any]) -> tuple[str, bool | None]:
    image = d["image"]
    if image.get("size_mb") is None:
        return str(image.get("why")), None
    return f"{image['size_mb']:.0f} MB ({image['image']})", None


def main() -> None:
    rows = [
        _row(
            "model_path",
            "service path ≥ 8× faster per window than the paper's PyG eager",
            _model_path,
        ),
        _row("model_path:same", "… and than PyG eager on the same network", _same_network),
        _row("http", "/predict at c=8: ≥ 50 % of echo, p99 ≤ 2× echo's, 0 errors", _http),
        _row("http:batch", "/predict/batch graphs/s ≥ PyG batched in-process", _batch),
        _row("training", "default run ≤ 1/20 of the paper's time, accuracy ≥ paper", _training),
        _row("footprint", "start to ready ≤ 3 s", _ready),
        _row("footprint:rss", "RSS ≤ 300 MB, both models, after 10,000 requests", _rss),
        _row("soak", "RSS growth < 10 % over a 10-minute soak at c=16, 0 errors", _soak),
        _row("footprint:image", "service image size", _image),
    ]
    text = table(["criterion", "measured", "", "from"], rows)
    print(text)
    (RESULTS / "summary.md").write_text(text + "\n")


if __name__ == "__main__":
    main()
