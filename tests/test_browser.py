"""The ``/demo`` page in Debian's headless chromium, against a real ``gnet serve``.

``make test-browser`` (deselected from ``make test``): a store filled by
``gnet train --publish`` (the service tests' fixture), two test demos written by
``gnet export-demo``, the dataset's keyframe images, and selenium driving
``/usr/bin/chromium`` through Debian's ``chromedriver``. The label the page
shows after every keyframe must be what ``POST /v1/models/{name}/predict``
answers for that prefix; the browser's console must stay free of errors.
Screenshots (desktop 1280×800, phone 390×844) and the first paint go to
``$GNET_TEST_ARTIFACTS`` (default ``tests/artifacts/browser``).
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from selenium import webdriver
from selenium.common.exceptions import TimeoutException
from selenium.webdriver.chrome.service import Service as ChromeService
from selenium.webdriver.common.action_chains import ActionChains
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
from selenium.webdriver.support.ui import Select, WebDriverWait

from tests.service_fixtures import REPO, Server, copy_store, gnet, trained_store  # noqa: F401

pytestmark = pytest.mark.browser

LONG, SHORT = "Chopping_14", "Take_Down_14"
ARTIFACTS = Path(os.environ.get("GNET_TEST_ARTIFACTS", REPO / "tests" / "artifacts" / "browser"))
DESKTOP, PHONE = (1280, 800), (390, 844)


@pytest.fixture(scope="module")
def examples(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> Path:
    folder = tmp_path_factory.mktemp("demo-examples")
    subprocess.run(
        gnet("export-demo", LONG, SHORT, "--out", str(folder), "--data-dir", str(data_root)),
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    subprocess.run(  # one stream of each kind: the true segments on the timeline
        gnet("export-demo", "--streams", "1", "--out", str(folder), "--data-dir", str(data_root)),
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    return folder


@pytest.fixture(scope="module")
def store(
    trained_store: Path,  # noqa: F811
    tmp_path_factory: pytest.TempPathFactory,
    data_root: Path,
) -> Path:
    """The service tests' store, and beside it the segments model as `make run` trains it."""
    root = tmp_path_factory.mktemp("browser")
    store = copy_store(trained_store, root / "store")
    subprocess.run(
        gnet(
            "train",
            *("--dataset", "maniac", "--model", "segments", "--no-progress"),
            *("--data-dir", str(data_root), "--out", str(root / "run-segments")),
            *("--publish", "segments", "--store", str(store)),
        ),
        cwd=REPO,
        check=True,
        capture_output=True,
    )
    return store


@pytest.fixture(scope="module")
def demo_server(store: Path, examples: Path, data_root: Path) -> Iterator[Server]:
    # GNET_BROWSER_STORE serves another store (a fully trained model: the README's screenshot)
    server = Server(
        os.environ.get("GNET_BROWSER_STORE") or store,
        demo_examples=str(examples),
        demo_images=str(data_root / "maniac_keyframes"),
    )
    try:
        yield server
    finally:
        server.stop()


@pytest.fixture(scope="module")
def browser() -> Iterator[webdriver.Chrome]:
    for tool in ("chromium", "chromedriver"):
        if shutil.which(tool) is None:
            pytest.fail(f"{tool} not found: apt-get install -y chromium chromium-driver")
    options = webdriver.ChromeOptions()
    options.binary_location = shutil.which("chromium") or ""
    for flag in ("--headless=new", "--no-sandbox", "--disable-dev-shm-usage", "--disable-gpu"):
        options.add_argument(flag)
    options.add_argument("--no-proxy-server")  # loopback only, whatever the environment says
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=ChromeService(shutil.which("chromedriver")), options=options)
    driver.set_script_timeout(30)
    try:
        yield driver
    finally:
        driver.quit()


@pytest.fixture
def page(browser: webdriver.Chrome, demo_server: Server) -> Iterator[webdriver.Chrome]:
    """``/demo`` opened at the desktop size; afterwards the console must hold no error."""
    viewport(browser, *DESKTOP)
    browser.get(f"{demo_server.url}/demo")
    wait_shown(browser, 0)  # the first test demo is loaded and its first keyframe answered
    yield browser
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
    assert not errors, f"browser console errors: {errors}"


def viewport(driver: webdriver.Chrome, width: int, height: int) -> None:
    driver.execute_cdp_cmd(
        "Emulation.setDeviceMetricsOverride",
        {"width": width, "height": height, "deviceScaleFactor": 1, "mobile": width < 600},
    )


def js(driver: webdriver.Chrome, script: str) -> Any:
    return driver.execute_script(script)


def wait_shown(driver: webdriver.Chrome, t: int, timeout: float = 60) -> None:
    """Until the page shows the answer after keyframe ``t`` (else what it says instead)."""
    try:
        WebDriverWait(driver, timeout).until(
            lambda d: js(d, "return document.body.dataset.shown") == str(t)
        )
    except TimeoutException:
        said = js(
            driver,
            "return [document.body.dataset.shown, document.getElementById('conn').textContent,"
            " document.getElementById('message').textContent]",
        )
        logs = driver.get_log("browser")
        raise AssertionError(
            f"the page never showed keyframe {t}: {said}; console {logs}"
        ) from None


def choose_example(driver: webdriver.Chrome, name: str) -> None:
    Select(driver.find_element(By.ID, "example")).select_by_value(name)
    wait_shown(driver, 0)
    js(driver, "document.activeElement.blur()")  # keys go to the page, not the select


def press(driver: webdriver.Chrome, key: str) -> None:
    ActionChains(driver).send_keys(key).perform()


def api_answers(server: Server, sequence: dict[str, Any], model: str) -> list[dict[str, Any]]:
    """What ``POST /predict`` answers for every prefix of the sequence."""
    keyframes = sequence["keyframes"]
    with httpx.Client(base_url=server.url, timeout=60) as http:
        answers = []
        for t in range(len(keyframes)):
            response = http.post(
                f"/v1/models/{model}/predict", json={"keyframes": keyframes[: t + 1]}
            )
            assert response.status_code == 200, response.text
            answers.append(response.json())
    return answers


def api_labels(server: Server, sequence: dict[str, Any]) -> list[dict[str, str]]:
    """The labels ``POST /predict`` answers for every prefix of the sequence."""
    return [
        {head: body[head]["label"] for head in ("recognition", "prediction")}
        for body in api_answers(server, sequence, "maniac")
    ]


def marks(driver: webdriver.Chrome, head: str) -> list[str]:
    return list(
        js(
            driver,
            f"return [...document.querySelectorAll('#tl-{head} .mark')].map(m => m.dataset.label)",
        )
    )


def save(driver: webdriver.Chrome, name: str) -> Path:
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    path = ARTIFACTS / name
    driver.save_screenshot(str(path))
    return path


def test_page_paints_labels_every_control_and_reports_first_paint(
    page: webdriver.Chrome,
) -> None:
    paints = js(
        page,
        "return Object.fromEntries(performance.getEntriesByType('paint')"
        ".map(e => [e.name, e.startTime]))",
    )
    navigation = js(page, "return performance.getEntriesByType('navigation')[0].toJSON()")
    assert "first-contentful-paint" in paints, paints
    ARTIFACTS.mkdir(parents=True, exist_ok=True)
    report = {
        "first_paint_ms": paints.get("first-paint"),
        "first_contentful_paint_ms": paints["first-contentful-paint"],
        "dom_content_loaded_ms": navigation["domContentLoadedEventEnd"],
        "transfer_bytes": navigation["transferSize"],
    }
    (ARTIFACTS / "first-paint.json").write_text(json.dumps(report, indent=2) + "\n")
    print(f"\n/demo first paint: {report}")
    unlabelled = js(
        page,
        "return [...document.querySelectorAll('select, input')]"
        ".filter(e => !e.labels.length).map(e => e.id)",
    )
    assert unlabelled == []
    nameless = js(
        page,
        "return [...document.querySelectorAll('button')]"
        ".filter(b => !(b.getAttribute('aria-label') || b.textContent.trim())).map(b => b.id)",
    )
    assert nameless == []
    options = [o.text for o in Select(page.find_element(By.ID, "model")).options]
    assert options[0].startswith("maniac") and any(o.startswith("msrc9") for o in options)


def test_long_demo_step_by_step_shows_the_api_answer_after_every_keyframe(
    page: webdriver.Chrome, demo_server: Server, examples: Path
) -> None:
    sequence = json.loads((examples / f"{LONG}.json").read_text())
    expected = api_labels(demo_server, sequence)
    choose_example(page, LONG)
    n = len(sequence["keyframes"])
    assert js(page, "return document.getElementById('counter').textContent") == f"1 / {n}"
    for t in range(n):
        if t:
            press(page, Keys.ARROW_RIGHT)
            wait_shown(page, t)
        shown = {
            "recognition": page.find_element(By.ID, "rec-top").text,
            "prediction": page.find_element(By.ID, "pred-top").text,
        }
        assert shown == expected[t], f"keyframe {t}"
        assert len(marks(page, "recognition")) == t + 1
        if t == n // 2:
            save(page, "desktop-mid-demo.png")
            image = page.find_element(By.ID, "frame-img")
            ids = sequence["source"]["keyframe_ids"]
            src = image.get_attribute("src") or ""
            assert src.endswith(f"/demo/images/{LONG}/{ids[t]}.png"), src
            assert js(page, "return document.getElementById('frame-img').naturalWidth") > 0
    assert marks(page, "recognition") == [e["recognition"] for e in expected]
    assert marks(page, "prediction") == [e["prediction"] for e in expected]
    verdicts = js(
        page, "return [...document.querySelectorAll('#tl-recognition .mark')].map(m => m.className)"
    )
    assert [("right" in v) for v in verdicts] == [e["recognition"] == "chopping" for e in expected]
    press(page, Keys.HOME)  # back over what was played: from the replies kept, no new request
    wait_shown(page, 0)
    assert page.find_element(By.ID, "rec-top").text == expected[0]["recognition"]


def test_short_demo_plays_to_the_end_and_survives_a_lost_connection(
    page: webdriver.Chrome, demo_server: Server, examples: Path
) -> None:
    sequence = json.loads((examples / f"{SHORT}.json").read_text())
    expected = api_labels(demo_server, sequence)
    n = len(sequence["keyframes"])
    choose_example(page, SHORT)
    Select(page.find_element(By.ID, "speed")).select_by_value("8")
    page.find_element(By.ID, "play").click()
    WebDriverWait(page, 30, poll_frequency=0.02).until(
        lambda d: int(js(d, "return document.body.dataset.shown || -1")) >= 2
    )
    js(page, "window.gnetDemo.dropConnection()")
    WebDriverWait(page, 15, poll_frequency=0.05).until(
        lambda d: "Connection restored" in d.find_element(By.ID, "message").text,
        "the page did not say it reconnected",
    )
    wait_shown(page, n - 1)
    WebDriverWait(page, 10).until(lambda d: js(d, "return !document.body.dataset.playing"))
    assert marks(page, "recognition") == [e["recognition"] for e in expected]
    assert marks(page, "prediction") == [e["prediction"] for e in expected]
    assert page.find_element(By.ID, "rec-top").text == expected[-1]["recognition"]
    assert page.find_element(By.ID, "counter").text == f"{n} / {n}"
    save(page, "desktop-end-of-short-demo.png")


def test_a_stream_shows_its_true_segments_against_the_answers(
    page: webdriver.Chrome, demo_server: Server, examples: Path
) -> None:
    name = "stream-carried-0"
    sequence = json.loads((examples / f"{name}.json").read_text())
    truth = [
        s["action"] for s in sequence["source"]["segments"] for _ in range(s["start"], s["end"])
    ]
    expected = api_labels(demo_server, sequence)
    n = len(sequence["keyframes"])
    choose_example(page, name)
    assert js(page, "return document.getElementById('tl-truth-row').hidden") is False
    titles = js(page, "return [...document.querySelectorAll('#tl-truth .mark')].map(m => m.title)")
    assert [t.split(": ")[1].removesuffix(" (true)") for t in titles] == truth
    Select(page.find_element(By.ID, "speed")).select_by_value("8")
    page.find_element(By.ID, "play").click()
    wait_shown(page, n - 1, timeout=120)
    assert marks(page, "recognition") == [e["recognition"] for e in expected]
    verdicts = js(
        page, "return [...document.querySelectorAll('#tl-recognition .mark')].map(m => m.className)"
    )
    right = [e["recognition"] == truth[t] for t, e in enumerate(expected)]
    assert [("right" in v) for v in verdicts] == right
    save(page, "desktop-stream.png")
    choose_example(page, LONG)  # a single demo has no true row
    assert js(page, "return document.getElementById('tl-truth-row').hidden") is True


def test_a_segments_model_shows_where_each_segment_began_and_ended(
    browser: webdriver.Chrome, demo_server: Server, examples: Path
) -> None:
    """The segments row is the model's own placing of its segments after the keyframe shown
    (each answer's segment since where it began, and the one it says ended), and the
    sentence under the top class says it in words, as `/predict` answers them."""
    name = "stream-carried-0"
    sequence = json.loads((examples / f"{name}.json").read_text())
    answers = api_answers(demo_server, sequence, "segments")
    n = len(sequence["keyframes"])
    painted: list[str | None] = [None] * n
    for t, answer in enumerate(answers):
        segment = answer["segment"]
        if segment["ended"]:
            ended = segment["ended"]
            painted[ended["start"] : ended["end"] + 1] = [ended["action"]] * (
                ended["end"] + 1 - ended["start"]
            )
        painted[segment["since"] : t + 1] = [segment["action"]] * (t + 1 - segment["since"])
    assert len(set(painted)) > 1, "the stream's answers never found a boundary"
    viewport(browser, *DESKTOP)
    browser.get(f"{demo_server.url}/demo?model=segments")
    wait_shown(browser, 0)
    choose_example(browser, name)
    Select(browser.find_element(By.ID, "speed")).select_by_value("8")
    browser.find_element(By.ID, "play").click()
    wait_shown(browser, n - 1, timeout=120)
    assert js(browser, "return document.getElementById('tl-segments-row').hidden") is False
    assert marks(browser, "segments") == painted
    assert marks(browser, "recognition") == [a["recognition"]["label"] for a in answers]
    last = answers[-1]["segment"]
    words = f"{last['action'].replace('_', ' ')} since keyframe {last['since'] + 1}"
    if last["ended"]:
        e = last["ended"]
        words += (
            f" · {e['action'].replace('_', ' ')} ended at keyframe {e['end'] + 1}"
            f" (began at {e['start'] + 1})"
        )
    assert browser.find_element(By.ID, "segment-now").text == words
    save(browser, "desktop-segments.png")
    browser.get(f"{demo_server.url}/demo?model=maniac")  # a model without segments: no row
    wait_shown(browser, 0)
    assert js(browser, "return document.getElementById('tl-segments-row').hidden") is True
    assert js(browser, "return document.getElementById('segment-now').hidden") is True
    errors = [e for e in browser.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
    assert not errors, f"browser console errors: {errors}"


@pytest.mark.parametrize(
    ("content", "words"),
    [
        ("{not json", "not valid JSON"),
        ('{"frames": []}', "frames: unknown field"),
        (
            json.dumps(
                {
                    "keyframes": [
                        {"nodes": [{"id": 1, "label": "Hand"}]},
                        {"nodes": [{"id": "x", "label": "Hand"}]},
                    ]
                }
            ),
            "keyframes[1].nodes[0].id",
        ),
        (
            json.dumps({"keyframes": [{"nodes": [{"id": 1, "label": "Dog"}]}]}),
            'keyframes[0].nodes[0].label: unknown object label "Dog"',
        ),
    ],
    ids=["not-json", "unknown-field", "bad-node-id", "unknown-label"],
)
def test_a_malformed_file_names_the_field(
    page: webdriver.Chrome, tmp_path: Path, content: str, words: str
) -> None:
    bad = tmp_path / "bad.json"
    bad.write_text(content)
    page.find_element(By.ID, "file").send_keys(str(bad))
    WebDriverWait(page, 10).until(lambda d: d.find_element(By.ID, "message").is_displayed())
    message = page.find_element(By.ID, "message").text
    assert "bad.json" in message and words in message, message
    assert js(page, "return document.body.dataset.shown") == "0"  # what was loaded stays


def test_phone_layout_fits_the_width(page: webdriver.Chrome) -> None:
    viewport(page, *PHONE)
    page.refresh()
    wait_shown(page, 0)
    press(page, Keys.ARROW_RIGHT)
    wait_shown(page, 1)
    assert js(page, "return document.documentElement.scrollWidth") <= PHONE[0]
    save(page, "phone.png")
    viewport(page, *DESKTOP)
    save(page, "desktop.png")
