"""The static HTML leaderboard: its data, its page, and the page in headless Chromium.

The browser tests drive Debian's chromium through its chromedriver with Selenium
(no downloaded browser). They skip where chromium, chromedriver or selenium is
missing, unless ``PZ_REQUIRE_BROWSER`` is set (CI sets it), then they fail.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import os
import re

import numpy as np
import pytest

from benchmarks.harness import run_model
from benchmarks.leaderboard import build_leaderboard
from benchmarks.protocol import Scene, get_model
from benchmarks.stats import KIND, summarize
from benchmarks.tables import table_data
from pz_dataset.cli import main as pz
from pz_dataset.io.reader import open_dataset

CHROMIUM = os.environ.get("PZ_CHROMIUM", "/usr/bin/chromium")
CHROMEDRIVER = os.environ.get("PZ_CHROMEDRIVER", "/usr/bin/chromedriver")
#: a model name that would run as a script if the page did not escape it
EVIL = '<script>window.pwned = 1</script> & "co"'
METRICS = ("mse", "mde", "chamfer", "emd")


class _Jitter:
    """A stochastic entry: the static guess plus seeded noise, with a full model card."""

    name = EVIL
    deterministic = False
    card = {"name": EVIL, "code": "https://example.org/jitter?a=1&b=<2>", "parameters": 1234567,
            "training_data": "PointZero train <v1>"}

    def predict(self, scene: Scene, num_samples: int, rng: np.random.Generator):
        base = np.repeat(scene.points[None], scene.num_frames, axis=0)
        return base[None] + rng.normal(scale=0.03, size=(num_samples, *base.shape))


def synthetic_results(name: str, groups: list[str], scale: float, seed: int) -> dict:
    """A results dict in run_model's layout with made-up errors (S = 3 samples per scene)."""
    rng = np.random.default_rng(seed)
    errors = {m: scale * rng.uniform(0.5, 1.5, size=(3, len(groups))) for m in METRICS}
    medoid = {m: e.mean(axis=0) for m, e in errors.items()}
    return {"results_version": "1", "model": name,
            "card": {"name": name, "parameters": "41M", "training_data": "none",
                     "code": "javascript:alert(1)"},
            "split": "test", "split_hash": "ab" * 32, "num_scenes": len(groups), "samples": 3,
            "statistic_kinds": KIND, "summary": summarize(errors, medoid, groups),
            "predictions_sha256": "cd" * 32, "scenes": []}


@pytest.fixture(scope="module")
def results_dir(dataset_dir, tmp_path_factory):
    """Real results of the analytic entries and a noisy one, a synthetic one, and junk."""
    out = tmp_path_factory.mktemp("results")
    ds = open_dataset(str(dataset_dir))
    models = [get_model(n) for n in ("static", "nearest-track", "rigid-fit")] + [_Jitter()]
    for i, model in enumerate(models):
        res = run_model(model, ds, split="all", samples=4, num_points=64, progress=False)
        if model.name == EVIL:
            res["predictions_sha256"] = "0123456789abcdef" * 4
        (out / f"{i}.json").write_text(json.dumps(res))
    cats = ["deformable", "articulated", "deformable", "rigid"]
    (out / "9-synthetic.json").write_text(json.dumps(synthetic_results("synth", cats, 0.02, 0)))
    (out / "notes.json").write_text("[1, 2, 3]")
    (out / "broken.json").write_text("{not json")
    (out / "readme.txt").write_text("not a results file")
    return out


@pytest.fixture(scope="module")
def site(results_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("site")
    build_leaderboard(results_dir, out)
    return out


def _embedded(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="leaderboard-data">(.*?)</script>',
                  page, re.S)
    return json.loads(m.group(1))


def test_build_writes_page_and_data(results_dir, tmp_path, caplog):
    with caplog.at_level(logging.WARNING, logger="benchmarks.leaderboard"):
        page_path = build_leaderboard(results_dir, tmp_path / "site")
    assert page_path == tmp_path / "site" / "index.html"
    skipped = " ".join(r.getMessage() for r in caplog.records)
    assert "notes.json" in skipped and "broken.json" in skipped and "readme" not in skipped
    data = json.loads((tmp_path / "site" / "results.json").read_text())
    assert [e["file"] for e in data["entries"]] == ["0.json", "1.json", "2.json", "3.json",
                                                    "9-synthetic.json"]
    assert data["statistics"] == KIND
    assert sorted(os.listdir(tmp_path / "site")) == ["index.html", "results.json"]  # no temp
    page = page_path.read_text()
    assert _embedded(page) == data
    # the marks are the tables' marks: one ranking code for Markdown, LaTeX and HTML
    results = [json.loads((results_dir / e["file"]).read_text()) for e in data["entries"]]
    cols = [(c["group"], c["metric"]) for c in data["columns"]]
    assert [g for g, _ in cols[::4]] == ["overall", "deformable", "articulated", "rigid"]
    assert data["rank_by"] == ["overall", "mde"]
    for stat in KIND:
        t = table_data(results, stat, cols)
        shown = {k: data["tables"][stat][k] for k in ("kind", "values", "marks", "ranks")}
        assert shown == {"kind": KIND[stat], "values": t.values, "marks": t.marks,
                         "ranks": t.ranks}
        # the synthetic entry has no scenes: no intervals on this board
        assert data["tables"][stat]["intervals"] == [] and not data["tables"][stat]["shared"]


def test_page_is_self_contained_and_escaped(site):
    page = (site / "index.html").read_text()
    assert "<script>window.pwned" not in page and "</script> &" not in page
    assert "&lt;script&gt;window.pwned = 1&lt;/script&gt; &amp; &quot;co&quot;" in page
    data_text = re.search(r'id="leaderboard-data">(.*?)</script>', page, re.S).group(1)
    assert "<" not in data_text and ">" not in data_text and "&" not in data_text
    # nothing to fetch: no src=, no stylesheet link; the only URL is the card's code link
    assert " src=" not in page and 'rel="stylesheet"' not in page
    assert re.findall(r'href="(https?://[^"]*)"', page) == [
        "https://example.org/jitter?a=1&amp;b=&lt;2&gt;"]
    assert 'href="javascript' not in page and "<td>javascript:alert(1)</td>" in page  # text
    assert page.count("<script") == 2


def _fixed_results(name, overall_mde, oracle_mde=None, groups=("rigid", "deformable")):
    """Results whose every value is 0.05 m but the overall MDE (None: no overall group)."""
    def stat(mde):
        out = {}
        for m in METRICS:
            vals = {g: 0.05 for g in groups}
            if mde is not None:
                vals["overall"] = mde if m == "mde" else 0.05
            out[m] = vals
        return out
    return {"model": name, "num_scenes": 3, "split_hash": "ab" * 32,
            "summary": {"mean": stat(overall_mde),
                        "oracle": stat(overall_mde if oracle_mde is None else oracle_mde)}}


@pytest.fixture()
def ranked_dir(tmp_path):
    out = tmp_path / "ranked"
    out.mkdir()
    # overall MDE as printed: c 1.00 and a 1.00 tie (0.010001 / 0.010004 m), b 3.00, d none
    for fname, res in (("1-a.json", _fixed_results("a", 0.010004, oracle_mde=0.04)),
                       ("2-b.json", _fixed_results("b", 0.03, oracle_mde=0.002)),
                       ("3-d.json", _fixed_results("d", None)),
                       ("4-c.json", _fixed_results("c", 0.010001))):
        (out / fname).write_text(json.dumps(res))
    return out


def _body_rows(page):
    body = page.split("<tbody>", 1)[1].split("</tbody>", 1)[0]
    return [(re.search(r'<td class="rank[^"]*">([^<]*)</td>', r).group(1),
             re.search(r'<span class="name">([^<]*)</span>', r).group(1))
            for r in body.split("</tr>")[:-1]]


def test_page_ranks_by_overall_mde_ties_and_missing(ranked_dir, tmp_path):
    page = build_leaderboard(ranked_dir, tmp_path / "site").read_text()
    data = json.loads((tmp_path / "site" / "results.json").read_text())
    assert [e["model"] for e in data["entries"]] == ["a", "b", "d", "c"]  # by file name
    assert data["tables"]["mean"]["ranks"] == [1, 3, None, 1]
    assert data["tables"]["oracle"]["ranks"] == [3, 1, None, 2]
    # rows as rendered at the default statistic: best first, the tie in file order,
    # the entry without an overall value last and unranked
    assert _body_rows(page) == [("1", "a"), ("1", "c"), ("3", "b"), ("–", "d")]
    assert 'data-sort="rank" class="rank pin pin-0" aria-sort="ascending"' in page


def test_page_pins_rank_entry_and_overall_columns(ranked_dir, tmp_path):
    page = build_leaderboard(ranked_dir, tmp_path / "site").read_text()
    head = page.split("<thead>", 1)[1].split("</thead>", 1)[0]
    row1, row2 = head.split("</tr>")[:2]
    ths1 = re.findall(r'<th ([^>]*)>(?:<button[^>]*>)?([^<]*)', row1)
    assert [t for _, t in ths1] == ["#", "Entry", "Overall", "Deformable", "Rigid", "Code",
                                    "Parameters", "Training data", "Statistic", "Scenes",
                                    "Split", "Predictions"]
    pinned = [t for a, t in ths1 if re.search(r'class="[^"]*\bpin\b', a)]
    assert pinned == ["#", "Entry", "Overall"]
    ths2 = re.findall(r'<th ([^>]*)>', row2)
    assert all(f"pin pin-{2 + k}" in ths2[k] and "overall" in ths2[k] for k in range(4))
    assert not any("pin" in a for a in ths2[4:])
    # every body cell of the pinned columns carries the same classes as its header
    for row in page.split("<tbody>", 1)[1].split("</tr>")[:-1]:
        cells = re.findall(r"<td ([^>]*)>", row)
        assert [re.search(r"pin-\d", c).group(0) if "pin-" in c else "" for c in cells][:7] \
            == ["pin-0", "pin-1", "pin-2", "pin-3", "pin-4", "pin-5", ""]
    # sticky at offsets that add up the fixed widths before them (em)
    css = page.split("<style>", 1)[1].split("</style>", 1)[0]
    assert re.search(r"\.pin \{[^}]*position: sticky", css)
    assert re.search(r"\.scroll \{[^}]*overflow-x: auto", css)
    lefts, widths = {}, {}
    for k, body in re.findall(r"\.pin-(\d) \{([^}]*)\}", css):
        lefts[int(k)] = float(re.search(r"left: ([\d.]+)(?:em)?;", body).group(1))
        widths[int(k)] = float(re.search(r" width: ([\d.]+)em", body).group(1))
    assert sorted(lefts) == list(range(6))
    for k in range(1, 6):
        assert lefts[k] == pytest.approx(lefts[k - 1] + widths[k - 1])


def test_higher_is_better_metric_ranks_and_sorts_descending(ranked_dir, tmp_path, monkeypatch):
    from benchmarks import metrics as registry

    acc = dataclasses.replace(registry.METRICS["mde"], name="acc", label="Acc",
                              higher_is_better=True)
    monkeypatch.setitem(registry.METRICS, "acc", acc)
    folder = tmp_path / "acc"
    folder.mkdir()
    for name, v in (("low", 0.1), ("high", 0.9), ("mid", 0.5)):
        res = _fixed_results(name, 0.02)
        res["summary"]["mean"]["acc"] = {"rigid": v, "deformable": v, "overall": v}
        (folder / f"{name}.json").write_text(json.dumps(res))
    data = json.loads((build_leaderboard(folder, tmp_path / "s").parent / "results.json")
                      .read_text())
    c = next(i for i, col in enumerate(data["columns"])
             if (col["group"], col["metric"]) == ("overall", "acc"))
    assert data["columns"][c]["higher_is_better"] is True
    marks = {e["model"]: data["tables"]["mean"]["marks"][i][c]
             for i, e in enumerate(data["entries"])}
    assert marks == {"high": "best", "mid": "second", "low": ""}


def test_build_errors(tmp_path, caplog):
    with pytest.raises(FileNotFoundError, match="no such folder"):
        build_leaderboard(tmp_path / "missing", tmp_path / "site")
    (tmp_path / "empty").mkdir()
    with pytest.raises(ValueError, match="no results JSON"):
        build_leaderboard(tmp_path / "empty", tmp_path / "site")
    (tmp_path / "empty" / "x.json").write_text(json.dumps({"model": "m", "summary": {}}))
    with pytest.raises(ValueError, match="no results JSON"):
        build_leaderboard(tmp_path / "empty", tmp_path / "site")
    assert "no 'num_scenes' key" in caplog.text
    nan = synthetic_results("nan", ["rigid"], 0.01, 1)
    nan["summary"]["mean"]["mde"]["rigid"] = float("nan")
    (tmp_path / "empty" / "x.json").write_text(json.dumps(nan))
    with pytest.raises(ValueError, match="no results JSON"):
        build_leaderboard(tmp_path / "empty", tmp_path / "site")
    assert "is not a finite number" in caplog.text
    assert not (tmp_path / "site").exists()


def test_cli_leaderboard(results_dir, tmp_path, capsys):
    assert pz(["bench", "leaderboard", str(results_dir), "--out", str(tmp_path / "s")]) == 0
    assert json.loads(capsys.readouterr().out)["out"] == str(tmp_path / "s" / "index.html")
    (tmp_path / "none").mkdir()
    assert pz(["bench", "leaderboard", str(tmp_path / "none"), "--out", str(tmp_path)]) == 2


# --- in the browser ---------------------------------------------------------------------

#: reads the table as rendered: per row the entry, the statistic and per metric cell its
#: text, class and computed style (one round trip instead of hundreds)
_READ_TABLE = """
return Array.from(document.querySelectorAll('#leaderboard tbody tr')).map(function (tr) {
  return {entry: Number(tr.dataset.entry), model: tr.querySelector('td.model').textContent,
          stat: tr.querySelector('td.stat').textContent,
          cells: Array.from(tr.querySelectorAll('td.metric')).map(function (td) {
            var s = getComputedStyle(td);
            return [td.textContent, td.className, s.fontWeight, s.textDecorationLine];
          })};
});
"""


@pytest.fixture(scope="module")
def browser(tmp_path_factory):
    """Headless Debian chromium through its chromedriver; nothing is downloaded."""
    missing = [p for p in (CHROMIUM, CHROMEDRIVER) if not os.access(p, os.X_OK)]
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.options import Options
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        missing.append("the selenium package")
    if missing:
        why = f"browser test needs {', '.join(missing)}"
        if os.environ.get("PZ_REQUIRE_BROWSER"):
            pytest.fail(f"{why} (PZ_REQUIRE_BROWSER is set)")
        pytest.skip(why)
    opts = Options()
    opts.binary_location = CHROMIUM
    for flag in ("--headless=new", "--no-sandbox", "--disable-gpu", "--disable-quic",
                 "--no-first-run", "--disable-background-networking",
                 "--disable-component-update", "--disable-sync", "--window-size=1600,900",
                 f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}"):
        opts.add_argument(flag)
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    with pytest.MonkeyPatch.context() as mp:
        mp.setenv("SE_OFFLINE", "true")  # Selenium Manager must not look for downloads
        driver = webdriver.Chrome(service=Service(executable_path=CHROMEDRIVER), options=opts)
    driver.set_page_load_timeout(30)
    yield driver
    driver.quit()


def _open(browser, site):
    browser.get((site / "index.html").as_uri())
    return json.loads((site / "results.json").read_text())


def _severe(browser):
    return [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]


def _header(browser, data, group, metric):
    from selenium.webdriver.common.by import By

    c = next(i for i, col in enumerate(data["columns"])
             if (col["group"], col["metric"]) == (group, metric))
    return browser.find_element(By.CSS_SELECTOR, f'th[data-sort="c{c}"]'), c


def _numbers(rows, c):
    return [None if r["cells"][c][0] == "–" else float(r["cells"][c][0]) for r in rows]


def _check_cells(rows, data, stat):
    table = data["tables"][stat]
    for r in rows:
        assert r["stat"] == stat
        for c, (text, cls, weight, decoration) in enumerate(r["cells"]):
            v, mark = table["values"][r["entry"]][c], table["marks"][r["entry"]][c]
            assert text == ("–" if v is None else f"{v:.2f}")
            own = [k for k in cls.split() if not k.startswith("pin")]
            assert sorted(own) == sorted(["metric", *([mark] if mark else [])])
            assert (weight == "700") == (mark == "best"), (r["model"], c, weight)
            assert ("underline" in decoration) == (mark == "second"), (r["model"], c)


def test_browser_page_loads_and_shows_every_entry(browser, site):
    data = _open(browser, site)
    assert _severe(browser) == []
    assert browser.title == "PointZero benchmark leaderboard"
    rows = browser.execute_script(_READ_TABLE)
    ranks = data["tables"]["mean"]["ranks"]
    best_first = sorted(range(len(ranks)), key=lambda i: (ranks[i] is None, ranks[i] or 0, i))
    assert [r["entry"] for r in rows] == best_first  # ranked by overall MDE
    assert sorted(r["model"] for r in rows) == sorted(e["model"] for e in data["entries"])
    assert EVIL in [r["model"] for r in rows]  # shown as text ...
    assert browser.execute_script("return window.pwned === undefined")  # ... never run
    assert browser.execute_script("return document.scripts.length") == 2
    _check_cells(rows, data, "mean")
    marks = {m for r in data["tables"]["mean"]["marks"] for m in r}
    assert marks == {"best", "second", ""}
    text = browser.find_element("css selector", "body").text
    assert "0123456789ab" in text and "0123456789abc" not in text  # shortened hash
    assert "1,234,567" in text and data["built"][:10] in text
    # control: the log check does see a script error
    browser.get("data:text/html,<script>throw new Error('control')</script>")
    assert any("control" in e["message"] for e in _severe(browser))


def test_browser_header_click_sorts_then_reverses(browser, site):
    data = _open(browser, site)
    th, c = _header(browser, data, "overall", "mde")
    th.click()
    rows = browser.execute_script(_READ_TABLE)
    nums = _numbers(rows, c)
    assert None not in nums and nums == sorted(nums) and len(set(nums)) > 2
    assert th.get_attribute("aria-sort") == "ascending"
    th.click()
    nums = _numbers(browser.execute_script(_READ_TABLE), c)
    assert nums == sorted(nums, reverse=True)
    assert th.get_attribute("aria-sort") == "descending"
    # a column with missing values: those stay last in both directions
    th2, c2 = _header(browser, data, "deformable", "emd")
    th2.click()
    nums = _numbers(browser.execute_script(_READ_TABLE), c2)
    assert nums[0] is not None and nums[1:] == [None] * (len(nums) - 1)
    assert th.get_attribute("aria-sort") is None
    ent = browser.find_element("css selector", 'th[data-sort="model"]')
    ent.click()
    models = [r["model"] for r in browser.execute_script(_READ_TABLE)]
    assert models == sorted(e["model"] for e in data["entries"])  # "<" sorts first
    ent.click()
    assert [r["model"] for r in browser.execute_script(_READ_TABLE)] == models[::-1]
    assert _severe(browser) == []


def test_browser_statistic_switch(browser, site):
    from selenium.webdriver.support.ui import Select

    data = _open(browser, site)
    th, c = _header(browser, data, "overall", "mse")
    th.click()
    evil = next(i for i, e in enumerate(data["entries"]) if e["model"] == EVIL)
    before = browser.execute_script(_READ_TABLE)
    for stat in ("oracle", "pooled_median", "first"):
        Select(browser.find_element("id", "statistic")).select_by_value(stat)
        rows = browser.execute_script(_READ_TABLE)
        _check_cells(rows, data, stat)
        assert browser.find_element("id", "kind").text == KIND[stat]
        nums = _numbers(rows, c)
        assert nums == sorted(nums)  # the sort is kept, on the new values
    # the noisy entry's oracle is below its mean: the values changed on the page
    Select(browser.find_element("id", "statistic")).select_by_value("oracle")
    after = {r["entry"]: r for r in browser.execute_script(_READ_TABLE)}
    was = {r["entry"]: r for r in before}
    assert float(after[evil]["cells"][c][0]) < float(was[evil]["cells"][c][0])
    assert browser.current_url.endswith("#oracle")
    browser.refresh()  # the statistic in the address is the one shown
    assert {r["stat"] for r in browser.execute_script(_READ_TABLE)} == {"oracle"}
    assert _severe(browser) == []


#: per row: the viewport rectangles of the rank, entry and overall cells, and whether
#: the point at each one's center hits that cell (nothing drawn over it)
_PINNED_RECTS = """
var out = [];
document.querySelectorAll('#leaderboard tbody tr').forEach(function (tr) {
  tr.querySelectorAll('td.pin').forEach(function (td) {
    var r = td.getBoundingClientRect();
    var hit = document.elementFromPoint((r.left + r.right) / 2, (r.top + r.bottom) / 2);
    out.push({cls: td.className, left: r.left, right: r.right,
              hit: hit !== null && (hit === td || td.contains(hit))});
  });
});
return out;
"""


def test_browser_1280_keeps_entry_and_overall_in_view(browser, site):
    data = _open(browser, site)
    old = browser.get_window_size()
    browser.set_window_size(1280, 900)
    try:
        browser.get((site / "index.html").as_uri())
        width = browser.execute_script("return window.innerWidth")
        assert width <= 1280
        sizes = browser.execute_script(
            "var s = document.querySelector('.scroll'); return [s.scrollWidth, s.clientWidth]")
        assert sizes[0] > sizes[1]  # the per-category columns scroll sideways
        n_overall = sum(c["group"] == "overall" for c in data["columns"])
        for scroll in ("0", "s.scrollWidth"):
            browser.execute_script(f"var s = document.querySelector('.scroll'); "
                                   f"s.scrollLeft = {scroll};")
            cells = browser.execute_script(_PINNED_RECTS)
            assert len(cells) == len(data["entries"]) * (2 + n_overall)
            for c in cells:
                assert 0 <= c["left"] < c["right"] <= width and c["hit"], (scroll, c)
        # scrolled to the end, the first category column has gone under the pinned ones
        first = browser.execute_script(
            "return document.querySelector('#leaderboard tbody tr td.metric:not(.pin)')"
            ".getBoundingClientRect().right")
        last_pin = max(c["right"] for c in cells)
        assert first <= last_pin
    finally:
        browser.set_window_size(old["width"], old["height"])
    assert _severe(browser) == []


def test_browser_higher_is_better_sorts_best_first(browser, tmp_path, monkeypatch):
    from benchmarks import metrics as registry

    acc = dataclasses.replace(registry.METRICS["mde"], name="acc", label="Acc",
                              higher_is_better=True)
    monkeypatch.setitem(registry.METRICS, "acc", acc)
    folder = tmp_path / "acc"
    folder.mkdir()
    for name, v in (("low", 0.1), ("high", 0.9), ("mid", 0.5)):
        res = _fixed_results(name, 0.02)
        for stat in res["summary"].values():
            stat["acc"] = {"rigid": v, "deformable": v, "overall": v}
        (folder / f"{name}.json").write_text(json.dumps(res))
    build_leaderboard(folder, tmp_path / "s")
    data = _open(browser, tmp_path / "s")
    th, c = _header(browser, data, "overall", "acc")
    th.click()
    assert [r["model"] for r in browser.execute_script(_READ_TABLE)] == ["high", "mid", "low"]
    assert th.get_attribute("aria-sort") == "descending"
    th.click()
    assert [r["model"] for r in browser.execute_script(_READ_TABLE)] == ["low", "mid", "high"]
    assert _severe(browser) == []


def test_board_shows_intervals_shared_ranks_and_differences(tmp_path, caplog):
    from tests.factories import PAIRED_MDE
    from tests.factories import scene_results as _scene_results

    A, B, C = PAIRED_MDE["ay"], PAIRED_MDE["bee"], PAIRED_MDE["cee"]

    folder = tmp_path / "res"
    folder.mkdir()
    for name, mde in (("cee", C), ("bee", B), ("ay", A)):
        (folder / f"{name}.json").write_text(json.dumps(_scene_results(name, mde)))
    page = build_leaderboard(folder, tmp_path / "site").read_text()
    data = json.loads((tmp_path / "site" / "results.json").read_text())
    assert [e["model"] for e in data["entries"]] == ["ay", "bee", "cee"]  # by file name
    mean = data["tables"]["mean"]
    results = [json.loads((folder / f"{n}.json").read_text()) for n in ("ay", "bee", "cee")]
    cols = [(c["group"], c["metric"]) for c in data["columns"]]
    t = table_data(results, "mean", cols)
    assert mean["shared"] and mean["ranks"] == [1, 1, 3] and mean["order"] == [0, 1, 2]
    assert mean["intervals"] == [[list(c) for c in row] for row in t.intervals]
    assert data["intervals"]["resamples"] == 10_000 and data["intervals"]["seed"] == 0
    c = cols.index(("overall", "mde"))
    lo, hi = mean["intervals"][0][c]
    assert f'{mean["values"][0][c]:.2f}<small class="ci">[{lo:.2f}, {hi:.2f}]</small>' in page
    # ay - cee: C is A + 1 m on every scene, so -100 cm exactly
    assert mean["differences"][0][2] == [-100.0, -100.0, -100.0]
    assert mean["differences"][1][1] is None
    assert mean["differences"][1][0][1] <= 0 <= mean["differences"][1][0][2]
    # first, mean, medoid, oracle, oracle_mde (the pooled medians have no intervals)
    assert page.count('<section class="differences"') == 5
    assert '<section class="differences" data-stat="mean">' in page  # shown, others hidden
    assert "an entry shares the rank of the best-placed entry" in page
    assert data["tables"]["pooled_median"]["intervals"] == []
    assert data["tables"]["pooled_median_subdataset"]["intervals"] == []
    assert data["tables"]["oracle_mde"]["shared"]
    assert data["display_units"] == {"mse": "1e-2 m^2"}
    # entries on different scenes: the board is built, without intervals, with a warning
    (folder / "dee.json").write_text(json.dumps(_scene_results("dee", A[:4], ids=["q0", "q1",
                                                                                "ep0", "ep1"])))
    with caplog.at_level(logging.WARNING, logger="benchmarks.leaderboard"):
        page = build_leaderboard(folder, tmp_path / "site2").read_text()
    warned = " ".join(r.getMessage() for r in caplog.records)
    assert "results 4 (dee) lacks 4 of the 8 scenes (ep2, ep3, ep4, ep5)" in warned
    assert "built without intervals" in warned
    data = json.loads((tmp_path / "site2" / "results.json").read_text())
    assert data["intervals"] is None and not data["tables"]["mean"]["shared"]
    assert 'small class="ci"' not in page.split("<script", 1)[0]


def test_browser_intervals_and_differences_follow_the_statistic(browser, tmp_path):
    from selenium.webdriver.support.ui import Select

    from tests.factories import PAIRED_MDE, scene_results

    folder = tmp_path / "res"
    folder.mkdir()
    for name, mde in PAIRED_MDE.items():
        (folder / f"{name}.json").write_text(json.dumps(scene_results(name, mde)))
    site = tmp_path / "site"
    build_leaderboard(folder, site)
    data = _open(browser, site)
    for stat in ("oracle", "mean"):
        Select(browser.find_element("id", "statistic")).select_by_value(stat)
        rows = browser.execute_script(_READ_TABLE)
        table = data["tables"][stat]
        assert [r["entry"] for r in rows] == table["order"]
        for r in rows:
            for c, cell in enumerate(r["cells"]):
                v, (lo, hi) = table["values"][r["entry"]][c], table["intervals"][r["entry"]][c]
                assert cell[0] == f"{v:.2f}[{lo:.2f}, {hi:.2f}]"
        shown = browser.execute_script(
            "return Array.from(document.querySelectorAll('section.differences'))"
            ".filter(function (s) { return !s.hidden; }).map(function (s) "
            "{ return s.dataset.stat; });")
        assert shown == [stat]
    assert _severe(browser) == []
