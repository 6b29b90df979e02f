"""The curator console in a real browser (Debian's chromium + chromium-driver, driven by selenium)
against a real `scorecard serve` on loopback, with keys of each role."""

from __future__ import annotations

import math
from collections.abc import Iterator

import httpx
import numpy as np
import pytest
from selenium import webdriver
from selenium.webdriver.common.by import By
from selenium.webdriver.common.keys import Keys
from selenium.webdriver.remote.webelement import WebElement

from browser import headless_chromium, wait_for
from scorecard.client import MemoryClient, Scene
from servers import ServerProcess

KEYS = {"admin": "admin-secret-key", "curator": "curator-secret-key", "agent": "agent-secret-key"}
BUFFER = "console"
DIM = 8
XSS = {"note": "<script>window.__xss = 1</script>", "img": '<img src="x" onerror="window.__xss = 2">'}


def scene_for(i: int) -> dict:
    """A hand-made scene with positions that identify the entry."""
    rng = np.random.default_rng(i)
    people = [{"x": float(rng.uniform(-3, 3)), "y": float(rng.uniform(-3, 3)), "vx": 0.8, "vy": -0.4,
               "radius": 0.25} for _ in range(1 + i % 3)]  # fmt: skip
    ranges = [2.0 + (k % 6) * 0.5 if k % 4 else 8.0 for k in range(72)]
    scene = {"version": 1, "robot": {"radius": 0.3, "v": 0.5, "omega": 0.2},
             "goal": {"x": 2.5, "y": -1.0 - 0.02 * i}, "action": {"index": 9, "v": 0.664, "omega": 0.971},
             "people": people,
             "lidar": {"angle_min": 0.0, "angle_increment": 2 * math.pi / 72, "range_max": 8.0, "ranges": ranges},
             "outcome": {"event": "human_collision" if i % 5 == 0 else "none", "success": i % 2 == 0,
                         "label_step": 10 + i, "q": 0.5, "value": 1.2, "advantage": -0.3},
             "map": "rooms-7", "episode": f"ood-0-{i:05d}", "step": 4 + i, "agent": "robot-a"}  # fmt: skip
    if i % 2:  # version 2: doors (one active, one not, one unknown), glass, the pose on the site map
        scene |= {"version": 2, "doors": [{"x0": 2.0, "y0": 1.5, "x1": 2.0, "y1": 2.5, "active": True},
                                          {"x0": -1.0, "y0": -2.0, "x1": -2.0, "y1": -2.0, "active": False},
                                          {"x0": 1.0, "y0": -2.5, "x1": 1.8, "y1": -2.5}],
                  "glass": [{"x0": 3.0, "y0": -1.0, "x1": 3.0, "y1": 1.0}],
                  "site_pose": {"x": 12.25, "y": -3.5, "heading": math.pi / 2}}  # fmt: skip
    return Scene.model_validate(scene).model_dump(mode="json", exclude_none=True)


@pytest.fixture(scope="module")
def console_server(tmp_path_factory) -> Iterator[ServerProcess]:
    base = tmp_path_factory.mktemp("console")
    keys = base / "keys.yaml"
    keys.write_text("keys:\n" + "".join(f"  - {{name: {role}-1, role: {role}, key: {key}}}\n"
                                        for role, key in KEYS.items()))  # fmt: skip
    server = ServerProcess(data_dir=None, keys_file=keys, log_path=base / "server.log").start()
    rng = np.random.default_rng(0)
    n = 60
    with MemoryClient(server.url, api_key=KEYS["admin"]) as mem:
        mem.create_buffer(BUFFER, dim=DIM, num_actions=29, capacity=1000)
        agents = ["robot-a" if i % 3 else "robot-b" for i in range(n)]
        metas = [{"scene": scene_for(i)} for i in range(n)]
        metas[-1] = {"scene": {**scene_for(n - 1), "map": XSS["img"], "episode": XSS["note"]}, **XSS}
        mem.store(BUFFER, rng.normal(size=(n, DIM)), np.arange(n) % 29, np.linspace(-0.9, 0.9, n),
                  agent_ids=agents, episode_ids=[f"ep-{i // 10}" for i in range(n)], steps=list(range(n)),
                  sources="online", metas=metas, positions=[[0.5 * i, -1.25] for i in range(n)])  # fmt: skip
    yield server
    server.stop()


@pytest.fixture(scope="module")
def driver() -> Iterator[webdriver.Chrome]:
    with headless_chromium() as browser:
        yield browser


def sign_in(driver: webdriver.Chrome, server: ServerProcess, role: str) -> None:
    # The tab's key is cleared from a page of the same origin that runs no console: cleared under
    # the console itself, a sign-in still in flight from the last test would store it again.
    driver.get(f"{server.url}/healthz")
    driver.execute_script("sessionStorage.clear()")
    driver.get(f"{server.url}/ui/")
    key = wait_for(
        driver, lambda d: d.find_element(By.ID, "key") if d.find_element(By.ID, "key").is_displayed() else None
    )
    key.send_keys(KEYS[role])
    driver.find_element(By.CSS_SELECTOR, "#login-form button").click()
    wait_for(driver, lambda d: d.find_element(By.ID, "who-role").text == role)


def rows(driver: webdriver.Chrome) -> list[WebElement]:
    return driver.find_elements(By.CSS_SELECTOR, "#entries tbody tr[data-id]")


def open_entry(driver: webdriver.Chrome, entry_id: int) -> None:
    driver.find_element(By.CSS_SELECTOR, f"#entries tbody tr[data-id='{entry_id}']").click()
    wait_for(driver, lambda d: d.find_element(By.CSS_SELECTOR, "#detail h2").text.startswith(f"Entry #{entry_id}"))


def floats(element: WebElement, *names: str) -> tuple[float, ...]:
    return tuple(float(element.get_attribute(n)) for n in names)


# -- the pages -------------------------------------------------------------------------------------


def test_console_pages_carry_a_strict_content_security_policy(console_server: ServerProcess) -> None:
    for path in ("/ui/", "/ui/console.js", "/ui/console.css"):
        r = httpx.get(console_server.url + path)
        assert r.status_code == 200, path
        csp = r.headers["content-security-policy"]
        assert "script-src 'self'" in csp and "default-src 'none'" in csp and "unsafe" not in csp
        assert r.headers["x-content-type-options"] == "nosniff"
    assert httpx.get(console_server.url + "/ui").status_code == 308
    assert httpx.get(console_server.url + "/ui/other.js").status_code == 404
    page = httpx.get(console_server.url + "/ui/").text
    assert "<script>" not in page and " on" not in page.replace("\n", " ").split("<body>")[1].split("=")[0]
    script = httpx.get(console_server.url + "/ui/console.js").text
    for sink in ("innerHTML", "outerHTML", "insertAdjacentHTML", "document.write", "eval(", "new Function"):
        assert sink not in script, sink


# -- a curator ---------------------------------------------------------------------------------------


def test_curator_signs_in_filters_and_sees_the_scene_of_an_entry(driver, console_server) -> None:
    sign_in(driver, console_server, "curator")
    assert driver.execute_script("return sessionStorage.getItem('scorecard.console.key')") == KEYS["curator"]
    assert KEYS["curator"] not in driver.current_url
    wait_for(driver, lambda d: len(rows(d)) == 50)  # one page of 50, never all 60
    stats = driver.find_element(By.ID, "stats").text
    assert "60 of 1000" in stats and "robot-a" in stats and "robot-b" in stats

    form = driver.find_element(By.ID, "filters")
    form.find_element(By.NAME, "agent_id").send_keys("robot-b")
    form.find_element(By.NAME, "q_min").send_keys("0")
    form.find_element(By.CSS_SELECTOR, "button[type=submit]").click()
    with MemoryClient(console_server.url, api_key=KEYS["curator"]) as mem:
        expected = [e.id for e in mem.iter_entries(BUFFER, agent_id="robot-b", q_min=0.0)]
        wait_for(driver, lambda d: [int(r.get_attribute("data-id")) for r in rows(d)] == expected)
        target = expected[1]
        open_entry(driver, target)
        scene = mem.get_entry(BUFFER, target).meta["scene"]

    svg = driver.find_element(By.CSS_SELECTOR, "#detail svg.scene")
    # Robot frame, ahead drawn up: an SVG point is (-y, -x).
    people = svg.find_elements(By.CSS_SELECTOR, "circle.scene-person")
    assert len(people) == len(scene["people"])
    for circle, person in zip(people, scene["people"]):
        assert floats(circle, "cx", "cy", "r") == pytest.approx(
            (-person["y"], -person["x"], person["radius"]), abs=1e-3
        )
    arrows = svg.find_elements(By.CSS_SELECTOR, "line.scene-velocity")
    for arrow, person in zip(arrows, scene["people"]):
        end = (-(person["y"] + person["vy"]), -(person["x"] + person["vx"]))
        assert floats(arrow, "x2", "y2") == pytest.approx(end, abs=1e-3)
    goal = svg.find_element(By.CSS_SELECTOR, ".scene-goal:not(.off-view) circle.goal-mark")
    assert floats(goal, "cx", "cy") == pytest.approx((-scene["goal"]["y"], -scene["goal"]["x"]), abs=1e-3)
    hits = svg.find_elements(By.CSS_SELECTOR, "circle.scene-lidar-hit")
    lidar = scene["lidar"]
    returns = [(i, r) for i, r in enumerate(lidar["ranges"]) if r < lidar["range_max"]]
    assert len(hits) == len(returns)
    i, r = returns[3]
    angle = lidar["angle_min"] + i * lidar["angle_increment"]
    assert floats(hits[3], "cx", "cy") == pytest.approx((-r * math.sin(angle), -r * math.cos(angle)), abs=1e-3)
    assert svg.find_elements(By.CSS_SELECTOR, "polyline.scene-action")
    detail = driver.find_element(By.ID, "detail").text
    assert scene["map"] in detail and scene["episode"] in detail and "robot-b" in detail


def shown(driver: webdriver.Chrome) -> tuple[list[int], list[int], int | None]:
    """What the console shows, read in one script: the page's entry ids, the rows marked
    current, and the id of the open entry (None while no entry is open)."""
    ids, current, entry = driver.execute_script("""
        const ids = (sel) => [...document.querySelectorAll(sel)].map((r) => Number(r.dataset.id));
        const h2 = document.querySelector("#detail h2");
        const m = h2 && /^Entry #(\\d+)/.exec(h2.textContent);
        return [ids("#entries tbody tr[data-id]"), ids("#entries tbody tr[data-id].current"),
                m ? Number(m[1]) : null];""")
    return ids, current, entry


def test_keyboard_moves_through_entries_and_pages(driver, console_server) -> None:
    with MemoryClient(console_server.url, api_key=KEYS["curator"]) as mem:
        ids = [e.id for e in mem.iter_entries(BUFFER)]
    assert len(ids) == 60
    first_page, second_page = ids[:50], ids[50:]
    sign_in(driver, console_server, "curator")
    wait_for(driver, lambda d: (lambda ids, _, entry: len(ids) == 50 and entry is not None)(*shown(d)))
    assert shown(driver) == (first_page, [ids[0]], ids[0])  # the page opens on its first entry
    body = driver.find_element(By.TAG_NAME, "body")
    # Each key, then what must be shown: the page, the one current row, the open entry.
    for key, page, entry in [("j", first_page, ids[1]), ("j", first_page, ids[2]), ("k", first_page, ids[1]),
                             ("n", second_page, ids[50]),  # the next page: the 10 entries after the first 50
                             ("k", first_page, ids[49]),  # up from a page's first row: the previous page's last
                             ("j", second_page, ids[50]),  # down from a page's last row: the next page's first
                             ("p", first_page, ids[0])]:  # fmt: skip
        before = shown(driver)[2]
        body.send_keys(key)
        wait_for(driver, lambda d: shown(d)[2] not in (None, before))  # noqa: B023 - the detail is redrawn last
        assert shown(driver) == (page, [entry], entry), key


def test_relabel_shows_the_history_and_the_next_query_sees_the_label(driver, console_server) -> None:
    sign_in(driver, console_server, "curator")
    wait_for(driver, lambda d: len(rows(d)) == 50)
    target = int(rows(driver)[4].get_attribute("data-id"))
    open_entry(driver, target)
    q = driver.find_element(By.ID, "relabel-q")
    q.clear()
    q.send_keys("-1")
    driver.find_element(By.ID, "relabel-reason").send_keys("walked into a person two steps later")
    driver.find_element(By.ID, "relabel-submit").click()
    history = wait_for(driver, lambda d: d.find_elements(By.CSS_SELECTOR, "#detail table.history tbody tr"))
    assert "walked into a person two steps later" in history[-1].text and "curator-1" in history[-1].text
    assert f"#{target}" in driver.find_element(By.ID, "audit-log").text
    with MemoryClient(console_server.url, api_key=KEYS["agent"]) as mem:
        key = np.asarray(MemoryClient(console_server.url, api_key=KEYS["curator"]).get_entry(BUFFER, target).key)
        hits = mem.query(BUFFER, key[None], k=1)
    assert hits.ids[0, 0] == target and hits.q[0, 0] == pytest.approx(-1.0)

    # In bulk: select two rows with the keyboard and relabel them together.
    body = driver.find_element(By.TAG_NAME, "body")
    for _ in range(2):
        body.send_keys("j")
        body.send_keys("x")
    wait_for(driver, lambda d: d.find_element(By.ID, "sel-count").text == "2 selected")
    chosen = [int(r.get_attribute("data-id")) for r in driver.find_elements(By.CSS_SELECTOR, "#entries tr.selected")]
    bulk_q = driver.find_element(By.ID, "bulk-q")
    bulk_q.clear()
    bulk_q.send_keys("0.25")
    driver.find_element(By.ID, "bulk-reason").send_keys("bulk review")
    driver.find_element(By.ID, "bulk-relabel").click()
    wait_for(driver, lambda d: d.find_element(By.ID, "sel-count").text == "0 selected")
    with MemoryClient(console_server.url, api_key=KEYS["curator"]) as mem:
        for entry_id in chosen:
            entry = mem.get_entry(BUFFER, entry_id)
            assert entry.q == pytest.approx(0.25) and entry.history[-1].reason == "bulk review"
    log = driver.find_element(By.ID, "audit-log").text
    assert all(f"#{i}" in log for i in chosen)


def test_bulk_delete_needs_a_second_click(driver, console_server) -> None:
    sign_in(driver, console_server, "curator")
    wait_for(driver, lambda d: len(rows(d)) == 50)
    doomed = [int(r.get_attribute("data-id")) for r in rows(driver)[-2:]]
    for entry_id in doomed:
        driver.find_element(By.CSS_SELECTOR, f"#entries tr[data-id='{entry_id}'] input[type=checkbox]").click()
    button = driver.find_element(By.ID, "bulk-delete")
    button.click()
    assert "Confirm" in button.text
    with MemoryClient(console_server.url, api_key=KEYS["curator"]) as mem:
        assert all(mem.get_entry(BUFFER, i) for i in doomed)  # not yet
        button.click()
        wait_for(driver, lambda d: not any(r.get_attribute("data-id") in map(str, doomed) for r in rows(d)))
        assert not {e.id for e in mem.iter_entries(BUFFER)} & set(doomed)


# -- an agent key ---------------------------------------------------------------------------------------


def test_an_agent_key_sees_what_it_cannot_do_and_the_server_refuses(driver, console_server) -> None:
    sign_in(driver, console_server, "agent")
    notice = wait_for(
        driver, lambda d: d.find_element(By.ID, "notice") if d.find_element(By.ID, "notice").is_displayed() else None
    )
    assert "cannot view entries, relabel, delete" in notice.text and "curator" in notice.text
    assert not rows(driver)
    assert driver.find_element(By.ID, "bulk-relabel").get_attribute("disabled") is not None
    stats = driver.find_element(By.ID, "stats").text
    assert "60 of 1000" in stats or "of 1000" in stats
    # The page only says so: the service itself refuses, whatever a client sends.
    headers = {"Authorization": f"Bearer {KEYS['agent']}"}
    r = httpx.patch(
        f"{console_server.url}/v1/buffers/{BUFFER}/entries/1", json={"q": -1, "reason": "x"}, headers=headers
    )
    assert r.status_code == 403 and r.json()["error"]["code"] == "forbidden"
    status = driver.execute_async_script(
        "const done = arguments[arguments.length - 1];"
        f"fetch('/v1/buffers/{BUFFER}/entries/1', {{method: 'PATCH', headers: {{'Authorization': 'Bearer '"
        " + sessionStorage.getItem('scorecard.console.key'), 'Content-Type': 'application/json'},"
        " body: JSON.stringify({q: -1, reason: 'from the page'})}).then(r => done(r.status));"
    )
    assert status == 403
    assert MemoryClient(console_server.url, api_key=KEYS["curator"]).get_entry(BUFFER, 1).history == []


# -- hostile strings ----------------------------------------------------------------------------------


def test_markup_in_an_entry_is_shown_as_text_and_never_runs(driver, console_server) -> None:
    with MemoryClient(console_server.url, api_key=KEYS["curator"]) as mem:
        target = max(e.id for e in mem.iter_entries(BUFFER))
        mem.relabel(
            BUFFER, target, 0.0, reason='<img src="x" onerror="window.__xss = 3"><script>window.__xss = 4</script>'
        )
    sign_in(driver, console_server, "curator")
    driver.find_element(By.ID, "goto-id").send_keys(str(target), Keys.ENTER)
    wait_for(driver, lambda d: d.find_element(By.CSS_SELECTOR, "#detail h2").text.startswith(f"Entry #{target}"))
    detail = driver.find_element(By.ID, "detail")
    wait_for(driver, lambda d: d.find_elements(By.CSS_SELECTOR, "#detail table.history tbody tr"))
    text = detail.text
    assert XSS["img"] in text and XSS["note"] in text  # as written, visible
    assert '<img src="x" onerror="window.__xss = 3">' in text
    assert not detail.find_elements(By.TAG_NAME, "img") and not detail.find_elements(By.TAG_NAME, "script")
    assert driver.execute_script("return window.__xss === undefined")


def test_doors_glass_and_the_site_pose_are_drawn(driver, console_server) -> None:
    sign_in(driver, console_server, "curator")
    wait_for(driver, lambda d: len(rows(d)) == 50)
    with MemoryClient(console_server.url, api_key=KEYS["curator"]) as mem:
        target = next(e for e in mem.iter_entries(BUFFER) if e.meta["scene"]["version"] == 2)
    scene = target.meta["scene"]
    open_entry(driver, target.id)
    svg = driver.find_element(By.CSS_SELECTOR, "#detail svg.scene")
    doors = svg.find_elements(By.CSS_SELECTOR, "g.scene-door")
    assert [d.get_attribute("data-active") for d in doors] == ["true", "false", "unknown"]
    assert [("active" in d.get_attribute("class").split()) for d in doors] == [True, False, False]
    for group, door in zip(doors, scene["doors"]):  # robot frame, ahead up: an SVG point is (-y, -x)
        gap = group.find_element(By.CSS_SELECTOR, "line.door-gap")
        assert floats(gap, "x1", "y1", "x2", "y2") == pytest.approx(
            (-door["y0"], -door["x0"], -door["y1"], -door["x1"]), abs=1e-3
        )
        assert len(group.find_elements(By.CSS_SELECTOR, "circle.door-jamb")) == 2
    active, inactive = (d.find_element(By.CSS_SELECTOR, "line.door-gap") for d in doors[:2])
    assert active.value_of_css_property("stroke") != inactive.value_of_css_property("stroke")  # told apart
    (glass,) = svg.find_elements(By.CSS_SELECTOR, "line.scene-glass")
    g = scene["glass"][0]
    assert floats(glass, "x1", "y1", "x2", "y2") == pytest.approx((-g["y0"], -g["x0"], -g["y1"], -g["x1"]), abs=1e-3)
    assert glass.value_of_css_property("stroke") == "rgb(143, 211, 244)"  # light blue
    legend = driver.find_element(By.CSS_SELECTOR, "#detail .legend").text
    assert "doors (3)" in legend and "active door" in legend and "glass" in legend
    detail = driver.find_element(By.ID, "detail").text
    assert "(12.25, -3.50) m, 90°" in detail  # the site pose
    assert f"({target.position[0]:.2f}, -1.25) m" in detail  # the entry's position on the site map
