"""The ``/demo`` routes: the page's files, the examples and images folders, and the
alias history the page's store view reads. The page in a browser is
``tests/test_browser.py``."""

from __future__ import annotations

import asyncio
import json
import subprocess
from pathlib import Path

import httpx
import pytest
from pydantic import ValidationError

from model_store import ModelStore
from service.app import create_app
from service.demo_files import ASSETS, PAGE_DIR
from service.settings import Settings
from tests.service_fixtures import (  # noqa: F401
    REPO,
    TOKEN,
    client,
    error_of,
    gnet,
    server,
    trained_store,
)

PAGE_BUDGET = 300_000  # bytes of HTML, CSS and JavaScript together (issue 13)


class AppClient:
    """GET requests to an app run in this process, without its lifespan (the demo
    routes need no model)."""

    def __init__(self, settings: Settings) -> None:
        self.app = create_app(settings)

    def get(self, path: str, headers: dict[str, str] | None = None) -> httpx.Response:
        async def one() -> httpx.Response:
            transport = httpx.ASGITransport(app=self.app)
            async with httpx.AsyncClient(transport=transport, base_url="http://gnet") as http:
                return await http.get(path, headers=headers)

        return asyncio.run(one())


@pytest.fixture(scope="module")
def examples(tmp_path_factory: pytest.TempPathFactory, data_root: Path) -> Path:
    """Two real demos as ``gnet export-demo`` writes them, and files that must not be served."""
    folder = tmp_path_factory.mktemp("examples")
    subprocess.run(
        gnet("export-demo", "Chopping_14", "Pushing_14", "--out", str(folder)),
        cwd=REPO,
        check=True,
        capture_output=True,
        env={"GNET_DATA_DIR": str(data_root), "PATH": "/usr/bin:/bin"},
    )
    (folder / "broken.json").write_text("{not json")
    (folder / "notes.txt").write_text("not an example")
    (folder.parent / "secret.json").write_text('{"keyframes": []}')
    return folder


@pytest.fixture
def demo(examples: Path, data_root: Path, tmp_path: Path) -> AppClient:
    settings = Settings(
        store=tmp_path / "store",
        demo_examples=examples,
        demo_images=data_root / "maniac_keyframes",
    )
    return AppClient(settings)


def test_page_and_its_files_are_served_with_etags(demo: AppClient) -> None:
    page = demo.get("/demo")
    assert page.status_code == 200 and page.headers["content-type"].startswith("text/html")
    assert page.text == (PAGE_DIR / "index.html").read_text()
    for name in ASSETS:
        path = "/demo" if name == "index.html" else f"/demo/static/{name}"
        first = demo.get(path)
        assert first.status_code == 200, name
        assert first.content == (PAGE_DIR / name).read_bytes()
        again = demo.get(path, headers={"If-None-Match": first.headers["etag"]})
        assert again.status_code == 304 and again.content == b""
    landing = demo.get("/")
    assert landing.status_code == 200 and 'href="/demo"' in landing.text


def test_page_fetches_nothing_from_another_host() -> None:
    for name in ASSETS:
        text = (PAGE_DIR / name).read_text()
        for scheme in ("http://", "https://", "//cdn", "@import"):
            hits = [line for line in text.splitlines() if scheme in line and "w3.org" not in line]
            assert not hits, f"{name} refers to another host: {hits}"


def test_page_weighs_at_most_300_kb() -> None:
    total = sum((PAGE_DIR / name).stat().st_size for name in ASSETS)
    assert total <= PAGE_BUDGET, f"{total} bytes"
    assert sorted(p.name for p in PAGE_DIR.iterdir()) == sorted(ASSETS)


@pytest.mark.parametrize(
    "path",
    [
        "/demo/static/..%2Fdemo_files.py",
        "/demo/static/../../settings.py",
        "/demo/static/demo.css.bak",
        "/demo/examples/..%2Fsecret",
        "/demo/examples/secret",
        "/demo/examples/broken",
        "/demo/examples/notes.txt",
        "/demo/examples/%2E%2E",
        "/demo/images/Chopping_14/1.png",
        "/demo/images/..%2F..%2Fmaniac/2461.png",
        "/demo/images/Nothing_99/2461.png",
    ],
)
def test_only_listed_names_are_served(demo: AppClient, path: str) -> None:
    response = demo.get(path)
    assert response.status_code in (404, 422), (path, response.status_code)
    assert "keyframes" not in response.text and "import" not in response.text
    error_of(response)


def test_examples_listing_names_action_and_length(demo: AppClient, examples: Path) -> None:
    listing = (demo.get("/demo/examples")).json()
    assert [e["name"] for e in listing["examples"]] == ["Chopping_14", "Pushing_14"]
    chopping = listing["examples"][0]
    body = json.loads((examples / "Chopping_14.json").read_text())
    assert chopping == {
        "name": "Chopping_14",
        "keyframes": len(body["keyframes"]),
        "action": "chopping",
        "split": "test",
    }
    assert "Chopping_14" in listing["images"] and len(listing["images"]) == 120
    served = demo.get("/demo/examples/Chopping_14")
    assert served.status_code == 200 and served.json() == body
    missing = error_of(demo.get("/demo/examples/Cutting_01"))
    assert missing["field"] == "name" and missing["allowed"] == ["Chopping_14", "Pushing_14"]


def test_keyframe_images_are_found_by_the_exported_ids(
    demo: AppClient, examples: Path, data_root: Path
) -> None:
    source = json.loads((examples / "Pushing_14.json").read_text())["source"]
    folder = data_root / "maniac_keyframes" / "test" / "PUSHING_SECs" / "Pushing_14"
    for keyframe_id in source["keyframe_ids"]:
        image = demo.get(f"/demo/images/Pushing_14/{keyframe_id}.png")
        assert image.status_code == 200 and image.headers["content-type"] == "image/png"
        assert image.content == (folder / f"KeyFrame_{keyframe_id:06d}.png").read_bytes()


def test_without_the_folders_the_page_still_answers(tmp_path: Path) -> None:
    http = AppClient(Settings(store=tmp_path / "store"))
    assert http.get("/demo").status_code == 200
    assert http.get("/demo/examples").json() == {"examples": [], "images": []}
    assert http.get("/demo/images/Chopping_14/2461.png").status_code == 404


def test_settings_refuse_a_missing_folder(tmp_path: Path) -> None:
    with pytest.raises(ValidationError, match="demo_images"):
        Settings(store=tmp_path, demo_images=tmp_path / "nowhere")
    assert Settings(store=tmp_path, demo_examples="").demo_examples is None


def test_alias_history_is_the_stores(
    client: httpx.Client,  # noqa: F811
    trained_store: Path,  # noqa: F811
) -> None:
    admin = {"Authorization": f"Bearer {TOKEN}"}
    body = client.get("/v1/models/maniac/history", headers=admin).json()
    expected = [c.to_dict() for c in ModelStore(trained_store).history("maniac")]
    assert body["model"] == "maniac" and len(expected) >= 1
    assert (body["total"], body["offset"]) == (len(expected), 0)
    assert [{**c, "time": c["time"][:19]} for c in body["changes"]] == [
        {**c, "time": str(c["time"])[:19]} for c in expected
    ]
    assert body["changes"][0]["alias"] == "production" and body["changes"][0]["from"] is None
    public = client.get("/v1/models/maniac/history").json()  # who wrote it: admins only
    assert [c["who"] for c in public["changes"]] == [None] * len(expected)
    assert expected[0]["who"] and body["changes"][0]["who"] == expected[0]["who"]
    page = client.get("/v1/models/maniac/history", params={"limit": 1, "offset": 0}).json()
    assert len(page["changes"]) == 1 and page["total"] == len(expected)
    assert client.get("/v1/models/maniac/history", params={"limit": 0}).status_code == 422
    assert error_of(client.get("/v1/models/nothing/history"))["status"] == 404
    # the alias PUT checks the token before the body: 401, even for a body that is not JSON
    for bad in (b"{not json", b'{"version": "x"}'):
        refused = client.put("/v1/models/maniac/aliases/production", content=bad)
        assert refused.status_code == 401, refused.text
