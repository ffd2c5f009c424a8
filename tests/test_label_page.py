"""The preference-labelling page: its JSON API (urllib) and one end-to-end session in headless Chromium.

The browser test needs the system ``chromium`` and ``chromedriver`` (Debian: ``apt-get install -y
chromium chromium-driver``) and ``selenium`` (the dev extra); nothing is downloaded at run time.
Without them it is skipped, or fails when the environment variable ``CI`` is set.
"""
from __future__ import annotations

import importlib.util
import json
import os
import shutil
import sqlite3
import threading
import urllib.error
import urllib.request
from pathlib import Path
from typing import Any, Iterator

import pytest
import torch
from tensordict import TensorDict

from navidiff import keys
from navidiff.rlhf.label_server import LabelServer, make_server
from navidiff.rlhf.label_store import LabelStore

REPO = Path(__file__).resolve().parents[1]
H = 20  # steps per segment
N_QUERIES = 4
WAIT_S = 20  # bound of every browser wait
CHROMIUM = os.environ.get("CHROMIUM_BIN") or shutil.which("chromium") or "/usr/bin/chromium"
CHROMEDRIVER = os.environ.get("CHROMEDRIVER") or shutil.which("chromedriver") or "/usr/bin/chromedriver"
INSTALL_HINT = (
    "the labelling-page browser test needs the system Chromium and its driver: "
    "`apt-get install -y chromium chromium-driver` (as root), and selenium: `pip install -e .[dev]` "
    f"(looked for {CHROMIUM} and {CHROMEDRIVER})"
)


@pytest.fixture(scope="module")
def segments() -> TensorDict:
    """2 * N_QUERIES real segments (2N, H): tiny env, straight-line robot, auto-resets, absorbing padding."""
    from navidiff.envs import make_env, make_env_config
    from navidiff.policies import make_linear_policy
    from navidiff.rlhf.segments import episodes_from_rollout, sample_segments

    env = make_env(make_env_config(["env=tiny", "batch_size=4", "seed=5"]), transforms=False)
    with torch.no_grad():
        rollout = env.rollout(40, make_linear_policy(env.cfg.time_step), break_when_any_done=False)
    segs = sample_segments(episodes_from_rollout(rollout), H, 2 * N_QUERIES, torch.Generator().manual_seed(0))
    assert segs.batch_size == (2 * N_QUERIES, H)
    return segs


class Served:
    """A store with N_QUERIES queries and a server on a free port, run in a thread."""

    def __init__(self, path: Path, segs: TensorDict) -> None:
        self.store = LabelStore(path)
        self.seg_ids = self.store.add_segments(segs, ids=[f"seg{i}" for i in range(segs.shape[0])])
        self.pairs = [(self.seg_ids[2 * i], self.seg_ids[2 * i + 1]) for i in range(N_QUERIES)]
        self.query_ids = [self.store.add_query(left, right) for left, right in self.pairs]
        self.server: LabelServer = make_server(self.store, port=0)
        self.url = self.server.url
        self.thread = threading.Thread(target=self.server.serve_forever, kwargs={"poll_interval": 0.05}, daemon=True)
        self.thread.start()

    def close(self) -> None:
        self.server.shutdown()
        self.server.server_close()
        self.thread.join(timeout=5)
        self.store.close()


@pytest.fixture
def served(tmp_path: Path, segments: TensorDict) -> Iterator[Served]:
    s = Served(tmp_path / "labels.sqlite", segments)
    try:
        yield s
    finally:
        s.close()


def _request(url: str, body: Any = None, raw: bytes | None = None,
             content_type: str = "application/json") -> tuple[int, Any]:
    """(status, decoded JSON) of a GET (no body) or POST; HTTP errors are returned, not raised."""
    data = raw if raw is not None else (None if body is None else json.dumps(body).encode())
    req = urllib.request.Request(url, data=data, method="GET" if data is None else "POST")
    if data is not None:
        req.add_header("Content-Type", content_type)
    try:
        with urllib.request.urlopen(req, timeout=10) as res:
            return res.status, json.loads(res.read())
    except urllib.error.HTTPError as err:
        return err.code, json.loads(err.read())


def _answer(served: Served, query_id: Any, choice: Any, annotator: Any = "tester") -> tuple[int, Any]:
    return _request(served.url + "api/answer", {"query_id": query_id, "choice": choice, "annotator": annotator})


# --- API, no browser ------------------------------------------------------------------------------
def test_server_binds_localhost_by_default(served: Served) -> None:
    assert served.server.server_address[0] == "127.0.0.1"


def test_query_payload_holds_both_segments_as_frames(served: Served, segments: TensorDict) -> None:
    status, q = _request(served.url + "api/query")
    assert status == 200
    assert q["query_id"] == served.query_ids[0] and q["remaining"] == N_QUERIES and q["dt"] == 0.25
    assert (q["left_id"], q["right_id"]) == served.pairs[0]
    for side, seg in (("left", segments[0]), ("right", segments[1])):
        frames = q[side]
        assert len(frames) == H
        for t, f in enumerate(frames):
            assert set(f) == {"robot", "goal", "people", "absorbing", "event"}
            robot = seg[keys.ROBOT_STATE][t].tolist()
            assert f["robot"] == pytest.approx([robot[0], robot[1], robot[4]], abs=1e-3)
            assert f["goal"] == pytest.approx(robot[5:7], abs=1e-3)
            mask = seg[keys.AGENT_MASK][t]
            assert len(f["people"]) == int(mask.sum())  # real agents only
            assert [p[3] for p in f["people"]] == seg[keys.AGENT_IS_STATIC][t][mask].int().tolist()
            assert f["absorbing"] == bool(seg["absorbing"][t]) and f["event"] == int(seg[keys.EVENT][t])


def test_page_and_assets_are_served_without_external_resources(served: Served) -> None:
    with urllib.request.urlopen(served.url, timeout=10) as res:
        html = res.read().decode()
        assert res.headers["Content-Type"].startswith("text/html")
    for element in ("left", "right", "btn-left", "btn-right", "btn-equal", "btn-skip", "remaining", "status", "annotator"):
        assert f'id="{element}"' in html, element
    for asset in ("label.js", "label.css"):
        with urllib.request.urlopen(served.url + asset, timeout=10) as res:
            text = res.read().decode()
        assert "http://" not in text and "https://" not in text, asset  # no CDN
    assert "http://" not in html and "https://" not in html
    status, err = _request(served.url + "nope")
    assert status == 404 and err["field"] == "path"


@pytest.mark.parametrize(
    ("body", "field", "value"),
    [
        ({"query_id": 1, "choice": "maybe", "annotator": "a"}, "choice", "maybe"),
        ({"query_id": 1, "annotator": "a"}, "choice", None),
        ({"query_id": "1", "choice": "left"}, "query_id", "1"),
        ({"query_id": True, "choice": "left"}, "query_id", True),
        ({"query_id": 1, "choice": "left", "annotator": 7}, "annotator", 7),
        ({"query_id": 1, "choice": "left", "annotator": "x" * 65}, "annotator", "x" * 65),
        ([1, "left"], "body", "list"),
    ],
)
def test_bad_answer_is_400_naming_field_value_and_allowed(served: Served, body: Any, field: str, value: Any) -> None:
    status, err = _request(served.url + "api/answer", body)
    assert status == 400, err
    assert err["field"] == field and err["value"] == value and "allowed" in err
    assert field in err["error"]
    if field == "choice":
        assert err["allowed"] == ["left", "right", "equal", "skip"]
        assert all(c in err["error"] for c in err["allowed"])
    assert served.store.counts()["labels"] == 0


def test_non_json_body_is_rejected(served: Served) -> None:
    status, err = _request(served.url + "api/answer", raw=b"{not json")
    assert status == 400 and err["field"] == "body"
    # A cross-site form post (no JSON content type) is refused: 415 names the header.
    status, err = _request(served.url + "api/answer", raw=b'{"query_id": 1, "choice": "left"}', content_type="text/plain")
    assert status == 415 and err["field"] == "Content-Type" and err["allowed"] == ["application/json"]
    assert served.store.counts()["labels"] == 0


@pytest.mark.parametrize("query_id", [999, -1, 2**70])
def test_unknown_query_is_404(served: Served, query_id: int) -> None:
    status, err = _answer(served, query_id, "left")
    assert status == 404 and err["field"] == "query_id" and err["value"] == query_id
    assert served.store.counts()["labels"] == 0


def test_concurrent_answers_to_one_query_store_one_label(served: Served) -> None:
    statuses: list[int] = []
    threads = [threading.Thread(target=lambda: statuses.append(_answer(served, served.query_ids[0], "right")[0]))
               for _ in range(6)]
    for t in threads:
        t.start()
    for t in threads:
        t.join(timeout=20)
    assert sorted(statuses) == [200] + [409] * 5
    assert len(served.store.labels()) == 1


def test_answered_query_is_409_and_skip_answers_it(served: Served) -> None:
    first = served.query_ids[0]
    status, nxt = _answer(served, first, "skip", annotator="")
    assert status == 200 and nxt["answered"] == first
    assert nxt["query_id"] == served.query_ids[1] and nxt["remaining"] == N_QUERIES - 1
    status, err = _answer(served, first, "left")
    assert status == 409 and err["field"] == "query_id" and err["value"] == first
    rows = served.store.labels(include_skipped=True)
    assert len(rows) == 1 and served.store.labels() == []
    row = rows[0]
    assert row["skipped"] is True and row["pref"] is None and row["teacher"] == "human:anonymous"
    assert (row["query_id"], row["left"], row["right"]) == (first, *served.pairs[0])


def test_done_after_the_last_query(served: Served) -> None:
    for qid, choice in zip(served.query_ids, ("left", "right", "equal", "skip")):
        status, nxt = _answer(served, qid, choice)
        assert status == 200
    assert nxt == {"answered": served.query_ids[-1], "done": True, "remaining": 0}
    assert _request(served.url + "api/query") == (200, {"done": True, "remaining": 0})
    assert [r["pref"] for r in served.store.labels()] == [0.0, 1.0, 0.5]


def test_recipe_adds_demo_queries(tmp_path: Path) -> None:
    spec = importlib.util.spec_from_file_location("label_recipe", REPO / "recipes" / "label.py")
    recipe = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(recipe)
    assert recipe.parse_args(["--store", "x.sqlite"]).port == 8765
    with LabelStore(tmp_path / "demo.sqlite") as store:
        qids = recipe.add_demo_queries(store, 2)
        assert store.counts() == {"segments": 4, "queries": 2, "labels": 0, "skipped": 0, "unanswered": 2}
        q = store.next_query()
        assert q["id"] == qids[0]
        assert store.segment(q["left"])["absorbing"].shape == (recipe.HORIZON,)


# --- the page in headless Chromium ----------------------------------------------------------------
def _browser_missing() -> str | None:
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not (os.path.isfile(p) and os.access(p, os.X_OK))]
    try:
        import selenium  # noqa: F401
    except ImportError:
        missing.append("the selenium package")
    return f"missing {', '.join(missing)}: {INSTALL_HINT}" if missing else None


@pytest.fixture
def driver(monkeypatch: pytest.MonkeyPatch) -> Iterator[Any]:
    why = _browser_missing()
    if why:
        if os.environ.get("CI"):
            pytest.fail(why)
        pytest.skip(why)
    # Never let selenium-manager look for or download a browser / driver, nor send usage stats.
    monkeypatch.setenv("SE_AVOID_STATS", "true")
    monkeypatch.setenv("SE_OFFLINE", "true")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = CHROMIUM
    for arg in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage",
                "--window-size=1100,900", "--no-first-run", "--disable-extensions"):
        opts.add_argument(arg)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    drv = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    try:
        drv.set_page_load_timeout(WAIT_S)
        drv.set_script_timeout(WAIT_S)
        yield drv
    finally:
        drv.quit()


def test_page_labels_three_queries_in_browser(driver: Any, served: Served) -> None:
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.common.keys import Keys
    from selenium.webdriver.support.ui import WebDriverWait

    wait = WebDriverWait(driver, WAIT_S, poll_frequency=0.05)
    body = lambda: driver.find_element(By.TAG_NAME, "body")  # noqa: E731
    frame = lambda side: int(driver.find_element(By.ID, side).get_attribute("data-frame"))  # noqa: E731

    def wait_query(qid: int | str) -> None:
        wait.until(lambda d: body().get_attribute("data-query-id") == str(qid),
                   message=f"query {qid} never shown; status: {driver.find_element(By.ID, 'status').text!r}")

    driver.get(served.url)
    wait_query(served.query_ids[0])
    assert driver.find_element(By.ID, "remaining").text == str(N_QUERIES)
    # Both canvases draw, and keep drawing: the animation runs.
    wait.until(lambda d: frame("left") > 0 and frame("right") > 0, message="canvases never drew a frame")
    f0 = frame("left")
    wait.until(lambda d: frame("left") >= f0 + 3, message="animation does not advance")
    steps = {int(driver.find_element(By.ID, "left").get_attribute("data-step"))}
    wait.until(lambda d: steps.add(int(d.find_element(By.ID, "left").get_attribute("data-step"))) or len(steps) >= 3,
               message="the step counter does not advance")

    name = driver.find_element(By.ID, "annotator")
    name.clear()
    name.send_keys("alice")
    assert driver.execute_script("return localStorage.getItem('navidiff.annotator')") == "alice"

    driver.find_element(By.ID, "btn-left").click()  # also moves the focus off the name field
    wait_query(served.query_ids[1])
    ActionChains(driver).send_keys(Keys.ARROW_RIGHT).perform()
    wait_query(served.query_ids[2])
    driver.find_element(By.ID, "btn-equal").click()
    wait_query(served.query_ids[3])
    assert driver.find_element(By.ID, "remaining").text == "1"

    rows = served.store.labels()
    assert [r["pref"] for r in rows] == [0.0, 1.0, 0.5]
    assert [r["query_id"] for r in rows] == served.query_ids[:3]
    assert [(r["left"], r["right"]) for r in rows] == served.pairs[:3]
    assert {r["teacher"] for r in rows} == {"human:alice"} and not any(r["skipped"] for r in rows)
    with sqlite3.connect(served.store.path) as con:
        raw = con.execute("SELECT query_id, left, right, pref, skipped, teacher FROM labels ORDER BY id").fetchall()
    assert raw == [(q, left, right, p, 0, "human:alice")
                   for q, (left, right), p in zip(served.query_ids, served.pairs, (0.0, 1.0, 0.5))]

    # The last one with "s" (skip): the page says done and the skip is stored.
    ActionChains(driver).send_keys("s").perform()
    wait_query("done")
    assert driver.find_element(By.ID, "remaining").text == "0"
    assert "done" in driver.find_element(By.ID, "status").text.lower()
    assert not driver.find_element(By.ID, "btn-left").is_enabled()
    last = served.store.labels(include_skipped=True)[-1]
    assert last["skipped"] and last["pref"] is None and last["query_id"] == served.query_ids[3]
    severe = [e for e in driver.get_log("browser") if e.get("level") == "SEVERE"]
    assert severe == [], severe
