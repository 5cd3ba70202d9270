"""The human-evaluation pages and their import: building, blinding, validation, and a real browser.

The fixture runs are hand-made predictions files over the smoke dataset's test split (no training): the "CRT"
names the right bin, the "ABEN" writes a broken sentence. The browser test drives Debian's Chromium with
Playwright; it skips (saying why) where either is absent, and installs nothing.
"""
import json
import shutil
from pathlib import Path

import pandas as pd
import pytest

from crt_core.cli import main
from crt_core.data.loading import load_scenes
from crt_core.data.records import DEST_NAMES, ref_key
from crt_core.report.human.human_import import SheetError, import_study
from crt_core.report.human.human_pages import ERROR_DEFINITIONS, MOS_SCALE, build_error_study, build_mos_study

CHROMIUM = shutil.which("chromium") or shutil.which("chromium-browser")


def _make_run(root: Path, method: str, data: Path) -> Path:
    run = root / f"smoke_{method}_g_s0"
    run.mkdir(parents=True)
    (run / "run.json").write_text(json.dumps({"profile": "smoke", "method": method, "condition": "g", "seed": 0}))
    (run / "config.json").write_text(json.dumps({"data_provenance": {"data_dir": str(data)}}))
    lines = []
    for s in load_scenes(data, "validation"):
        for i, o in enumerate(s.objects):
            pred = f"move the object to the {DEST_NAMES[o.dest_box]} box" if method == "crt" else "move the the"
            lines.append(json.dumps({"key": ref_key(s.image_file, i), "dest_box": o.dest_box, "prediction": pred,
                                     "references": list(o.instructions)}))
    (run / "predictions.jsonl").write_text("\n".join(lines) + "\n")
    return run


@pytest.fixture(scope="module")
def runs(tmp_path_factory, smoke_dataset):
    root = tmp_path_factory.mktemp("human-runs")
    return {m: _make_run(root, m, smoke_dataset) for m in ("aben", "crt")}


@pytest.fixture(scope="module")
def mos_study(tmp_path_factory, runs):
    out = tmp_path_factory.mktemp("mos-study")
    build_mos_study([runs["aben"], runs["crt"]], out, n=4, seed=1)
    return out


def _page_study(page: Path) -> dict:
    text = page.read_text(encoding="utf-8")
    blob = text.split('<script type="application/json" id="study">', 1)[1].split("</script>", 1)[0]
    return json.loads(blob)


def _write_mos_csv(study_dir: Path, rater: str, rating_of, name: str | None = None) -> Path:
    study = json.loads((study_dir / "study.json").read_text())
    key = pd.read_csv(study_dir / "key.csv", dtype=str)
    rows = [{"study": study["id"], "rater": rater, "row_id": r.row_id, "item_id": r.item_id,
             "rating": rating_of(r)} for r in key.itertuples()]
    path = study_dir / (name or f"mos_{rater}.csv")
    pd.DataFrame(rows).to_csv(path, index=False)
    return path


def test_mos_page_is_self_contained_and_blinded(mos_study):
    page = mos_study / "page" / "index.html"
    text = page.read_text(encoding="utf-8")
    key = pd.read_csv(mos_study / "key.csv", dtype=str)
    assert len(key) == 12 and sorted(set(key["system"])) == ["aben", "crt", "reference"]
    # nothing from outside: no http(s) resource, no CDN; every image is a local file beside the page
    assert "http://" not in text and "https://" not in text and "<link" not in text
    study = _page_study(page)
    assert [it["row"] for it in study["items"]] == list(key["row_id"])
    for it in study["items"]:
        assert (page.parent / it["image"]).is_file() and set(it) == {"row", "item", "image", "sentence"}
    # blinded: no system name and no (image, object) key anywhere in the page
    for word in ("aben", "ABEN", "CRT", '"crt"', "reference\""):
        assert word not in json.dumps(study), word
    assert not any(k in text for k in key["key"])
    assert [s["label"] for s in study["scale"]] == [label for _, label in MOS_SCALE]
    assert "Very bad" in text and "Very good" in text


def test_import_gives_the_mos_table_and_refuses_bad_sheets(mos_study, tmp_path):
    values = {"reference": "5", "aben": "1", "crt": "3"}
    a = _write_mos_csv(mos_study, "alice", lambda r: values[r.system])
    b = _write_mos_csv(mos_study, "bob", lambda r: {"reference": "4", "aben": "2", "crt": "4"}[r.system])
    res = import_study([a, b, mos_study / "key.csv"])            # DIR/*.csv: the key itself is skipped
    s = res["analysis"]["systems"]
    assert s["reference"]["mean"] == pytest.approx(4.5) and s["aben"]["mean"] == pytest.approx(1.5)
    assert s["crt"]["mean"] == pytest.approx(3.5) and s["crt"]["n"] == 8
    assert res["analysis"]["raters"] == 2 and res["analysis"]["items"] == 4
    md = res["markdown"]
    assert "3.5 ± 0.5" in md and "Wilcoxon signed-rank" in md and "2 rater(s), 4 item(s)" in md
    assert (mos_study / "table_mos.md").is_file()
    # a rater twice
    twice = _write_mos_csv(mos_study, "alice", lambda r: "3", name="again.csv")
    with pytest.raises(SheetError, match=r"again.csv: line 2: field 'rater': rater 'alice' is also in"):
        import_study([a, twice])
    twice.unlink()
    # a sheet of another study's key
    other = _write_mos_csv(mos_study, "carol", lambda r: "3", name="other.csv")
    other.write_text(other.read_text().replace(json.loads((mos_study / "study.json").read_text())["id"],
                                               "0123456789ab"))
    with pytest.raises(SheetError, match=r"other.csv: line 2 \(row r0001\): field 'study': '0123456789ab' is "
                                         r"another study's sheet"):
        import_study([other])
    other.unlink()
    # missing items
    short = _write_mos_csv(mos_study, "dave", lambda r: "3", name="short.csv")
    lines = short.read_text().splitlines()
    short.write_text("\n".join(lines[:-2]) + "\n")
    with pytest.raises(SheetError, match=r"short.csv: field 'row_id': 2 of the key's 12 rows are missing"):
        import_study([short])
    short.unlink()


def test_corrupted_csv_exits_2_naming_row_and_field(mos_study, capsys):
    bad = _write_mos_csv(mos_study, "erin", lambda r: "3", name="bad.csv")
    lines = bad.read_text().splitlines()
    lines[3] = lines[3][: lines[3].rindex(",")] + ",7"          # line 4 of the file: a rating of 7
    lines[5] = lines[5][: lines[5].rindex(",")] + ","           # line 6: not rated
    bad.write_text("\n".join(lines) + "\n")
    assert main(["human", "import", str(bad)]) == 2
    err = capsys.readouterr().err
    assert "bad.csv: line 4 (row r0003): field 'rating': expected an integer 1-5, got '7'" in err
    assert "bad.csv: line 6 (row r0005): field 'rating': empty (item not rated)" in err
    bad.unlink()


def test_error_page_and_import(runs, tmp_path):
    out = tmp_path / "errors"
    assert main(["human", "errors", "--run", str(runs["crt"]), "--out", str(out), "--n", "5"]) == 0
    study = _page_study(out / "page" / "index.html")
    assert [c["code"] for c in study["categories"]] == ["STE", "MTE", "DE", "SE", "O"]
    assert "Spatial referring expression error" in (out / "page" / "index.html").read_text()
    assert [name for _, name, _ in ERROR_DEFINITIONS][3] == "Spatial referring expression error"
    # a second build into the same folder is refused (the key must not change under collected answers)
    assert main(["human", "errors", "--run", str(runs["crt"]), "--out", str(out), "--n", "5"]) == 2
    key = pd.read_csv(out / "key.csv", dtype=str)
    sid = study["id"]
    rows = [{"study": sid, "rater": "ann", "row_id": r, "STE": int(k == 0), "MTE": 0, "DE": 0, "SE": int(k < 2),
             "O": 0, "no_error": int(k >= 2)} for k, r in enumerate(key["row_id"])]
    pd.DataFrame(rows).to_csv(out / "errors_ann.csv", index=False)
    res = import_study([out / "errors_ann.csv"])
    counts = res["analysis"]["counts"].set_index("category")
    assert counts.loc["STE", "count"] == 1 and counts.loc["SE", "count"] == 2 and counts.loc["DE", "count"] == 0
    assert counts.loc["SE", "labelled by"] == "human"
    assert "spatial referring expression error" in res["markdown"]
    rows[1]["no_error"] = 1                                       # SE marked and "no error": contradictory
    pd.DataFrame(rows).to_csv(out / "errors_ann.csv", index=False)
    with pytest.raises(SheetError, match=r"line 3 \(row e0002\): field 'no_error': 1 but 1 error"):
        import_study([out / "errors_ann.csv"])


def test_mos_needs_an_aben_and_a_crt_run(runs, tmp_path):
    assert main(["human", "mos", "--run", str(runs["crt"]), "--out", str(tmp_path / "x")]) == 2


# ------------------------------------------------------------------------------------------------ the browser
def _browser():
    if CHROMIUM is None:
        pytest.skip("Chromium is not installed (Debian: apt-get install -y chromium; .ci/run does it)")
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        pytest.skip("the playwright Python package is not installed (pip install -e .[dev])")
    return sync_playwright


def _expect():
    """Playwright's auto-waiting assertions (they poll until the page shows the state, up to their timeout)."""
    from playwright.sync_api import expect

    return expect


def _past_practice(page, n_items: int, keys: tuple[str, ...] = ("3",)) -> None:
    """The page opens on the practice item (not scored); answer it with ``keys`` and go on to item 1."""
    expect = _expect()
    expect(page.locator("#progress")).to_have_text(f"practice item (not scored) · then {n_items} items")
    expect(page.locator("#practice-banner")).to_be_visible()
    for key in keys:
        page.keyboard.press(key)
    expect(page.locator("#progress")).to_have_text(f"item 1 of {n_items} · 0 answered")


def _export_csv(page, folder: Path) -> Path:
    """Press Export CSV and save the download in ``folder`` under the page's own file name."""
    with page.expect_download() as info:
        page.click("#export")
    path = folder / info.value.suggested_filename
    info.value.save_as(path)
    return path


def _wait_until_stored(context, folder: Path, study_id: str, rater: str, pos: int, answered: int) -> None:
    """Wait until the browser itself holds the page's saved state (rater, position, answers) before a reload.

    The page writes localStorage synchronously, but Chromium hands each write to its browser process
    asynchronously, and a reloaded document reads from there: on a loaded machine a reload could overtake the
    writes (seen once in 20 runs: the page came back on its start screen). A second page of the same file://
    origin sees the writes only once the browser has them, so the test waits for that state, never for a time."""
    probe_file = folder / "probe.html"
    probe_file.write_text("<!DOCTYPE html><title>probe</title>", encoding="utf-8")
    probe = context.new_page()
    try:
        probe.goto(probe_file.resolve().as_uri())
        key = f"crt-human/{study_id}/"
        probe.wait_for_function(
            """([key, rater, pos, answered]) => {
                 if (localStorage.getItem(key + "last-rater") !== rater) return false;
                 const st = JSON.parse(localStorage.getItem(key + rater) || "{}");
                 return st.pos === pos && Object.keys(st.answers || {}).length === answered; }""",
            arg=[key, rater, pos, answered])
    finally:
        probe.close()


LAUNCH_ARGS = ["--no-sandbox", "--disable-gpu", "--disable-background-networking", "--disable-component-update",
               "--disable-sync", "--no-first-run", "--disable-quic"]


def test_rate_in_chromium_reload_export_import(tmp_path, runs):
    sync_playwright = _browser()
    study_dir = tmp_path / "study"
    build_mos_study([runs["aben"], runs["crt"]], study_dir, n=3, seed=2)
    key = pd.read_csv(study_dir / "key.csv", dtype=str).set_index("row_id")
    n_rows = len(key)
    # what the "rater" types: reference 5, CRT 4 or 3 by item, ABEN 1 or 2 by item
    item_no = {item: k for k, item in enumerate(sorted(set(key["item_id"])))}

    def rating_for(row_id):
        system, item = key.loc[row_id, "system"], item_no[key.loc[row_id, "item_id"]]
        return {"reference": 5, "crt": 4 - item % 2, "aben": 1 + item % 2}[system]

    typed = {}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS)
        try:
            context = browser.new_context(viewport={"width": 1366, "height": 768}, accept_downloads=True)
            page = context.new_page()
            page.goto((study_dir / "page" / "index.html").resolve().as_uri())
            page.fill("#rater", "tester")
            page.keyboard.press("Enter")
            _past_practice(page, n_rows)
            page.wait_for_function("document.getElementById('scene').complete && "
                                   "document.getElementById('scene').naturalWidth > 0")
            shot = tmp_path / "mos_item.png"
            page.screenshot(path=str(shot))
            # the scene, the sentence and the labelled scale are all inside the 1366x768 viewport
            for sel in ("#scene", "#sentence", ".choice[data-v='1']", ".choice[data-v='5']", "#export"):
                box = page.locator(sel).bounding_box()
                assert box is not None and box["y"] >= 0 and box["y"] + box["height"] <= 768, sel
                assert box["x"] >= 0 and box["x"] + box["width"] <= 1366, sel
            assert page.locator(".choice[data-v='3']").inner_text().split() == ["3", "Normal"]
            for k in range(n_rows - 1):               # rate all but the last, keyboard only
                row = page.get_attribute("#work", "data-row")
                typed[row] = rating_for(row)
                page.keyboard.press(str(typed[row]))
                assert page.text_content("#progress") == f"item {k + 2} of {n_rows} · {k + 1} answered"
            page.keyboard.press("ArrowLeft")          # back one, then forward again
            assert page.text_content("#progress") == f"item {n_rows - 1} of {n_rows} · {n_rows - 1} answered"
            page.keyboard.press("ArrowRight")
            sid = json.loads((study_dir / "study.json").read_text())["id"]
            _wait_until_stored(context, tmp_path, sid, "tester", pos=n_rows - 1, answered=n_rows - 1)
            page.reload()                            # answers and position survive a reload
            # wait for the state the page's script restores (reading at once raced it: '' == 'rater: tester')
            expect = _expect()
            expect(page.locator("#who")).to_have_text("rater: tester")
            expect(page.locator("#progress")).to_have_text(f"item {n_rows} of {n_rows} · {n_rows - 1} answered")
            expect(page.locator("#notice")).to_contain_text(f"{n_rows - 1} of {n_rows} answered")
            row = page.get_attribute("#work", "data-row")
            typed[row] = rating_for(row)
            page.keyboard.press(str(typed[row]))
            assert f"All {n_rows} answered" in page.text_content("#notice")
            csv_path = _export_csv(page, study_dir)
            # a second rater sees another order of the same rows
            page.click("#change")
            page.fill("#rater", "tester2")
            page.keyboard.press("Enter")
            _past_practice(page, n_rows, ("ArrowRight",))          # a new rater gets the practice item too
            order2 = []
            for _ in range(n_rows):
                order2.append(page.get_attribute("#work", "data-row"))
                page.keyboard.press("ArrowRight")
        finally:
            browser.close()
    assert len(typed) == n_rows and sorted(order2) == sorted(key.index) and order2 != list(typed)
    exported = pd.read_csv(csv_path, dtype=str)
    assert dict(zip(exported["row_id"], exported["rating"].astype(int))) == typed
    res = import_study([csv_path])
    expected = pd.DataFrame({"system": key.loc[list(typed), "system"].to_numpy(), "r": list(typed.values())})
    for system, group in expected.groupby("system"):
        got = res["analysis"]["systems"][system]
        assert got["mean"] == pytest.approx(group["r"].mean()) and got["n"] == len(group)
        assert got["std"] == pytest.approx(group["r"].std(ddof=1))
    assert res["analysis"]["raters"] == 1 and res["analysis"]["test"]["n_pairs"] == 3
    assert "Wilcoxon" in res["markdown"]


def test_annotate_errors_in_chromium(tmp_path, runs):
    sync_playwright = _browser()
    study_dir = tmp_path / "errors"
    build_error_study(runs["crt"], study_dir, n=4, seed=0)
    rows = list(pd.read_csv(study_dir / "key.csv", dtype=str)["row_id"])
    # keys typed per row, by the row's number: 1 = STE, 4 = SE, 0 = no error; 1 then 1 again toggles STE off
    plan = {rows[0]: ["1", "4"], rows[1]: ["0"], rows[2]: ["1", "1", "0"], rows[3]: ["4"]}
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS)
        try:
            page = browser.new_context(viewport={"width": 1366, "height": 768}).new_page()
            page.goto((study_dir / "page" / "index.html").resolve().as_uri())
            assert "Spatial referring expression error" in page.inner_text("#instructions")
            page.fill("#rater", "annotator1")
            page.keyboard.press("Enter")              # starts; does not also move on to the practice's end
            _past_practice(page, 4, ("1", "0", "Enter"))   # toggles in practice; Enter goes on to item 1
            page.wait_for_function("document.getElementById('scene').naturalWidth > 0")
            page.screenshot(path=str(tmp_path / "errors_item.png"))
            for sel in ("#scene", "#sentence", ".choice[data-v='STE']", ".choice[data-v='none']"):
                box = page.locator(sel).bounding_box()
                assert box is not None and box["y"] + box["height"] <= 768, sel
            for _ in rows:
                row = page.get_attribute("#work", "data-row")
                for key in plan[row]:
                    page.keyboard.press(key)
                page.keyboard.press("Enter")
            csv_path = _export_csv(page, study_dir)
        finally:
            browser.close()
    got = pd.read_csv(csv_path, dtype=str).set_index("row_id")
    assert got.loc[rows[0], ["STE", "SE", "no_error"]].tolist() == ["1", "1", "0"]
    assert got.loc[rows[1], "no_error"] == "1" and got.loc[rows[2], ["STE", "no_error"]].tolist() == ["0", "1"]
    counts = import_study([csv_path])["analysis"]["counts"].set_index("category")
    assert counts.loc["STE", "count"] == 1 and counts.loc["SE", "count"] == 2 and counts.loc["MTE", "count"] == 0


# ------------------------------------------------------------------------------------------------ import messages

@pytest.fixture
def fresh_mos_study(tmp_path, runs):
    out = tmp_path / "mos"
    build_mos_study([runs["aben"], runs["crt"]], out, n=4, seed=2)
    return out


def test_an_empty_csv_a_folder_and_a_missing_file_exit_2_naming_the_file(fresh_mos_study, capsys):
    empty = fresh_mos_study / "empty.csv"
    empty.write_text("", encoding="utf-8")
    assert main(["human", "import", str(empty)]) == 2
    assert f"{empty}: empty file" in capsys.readouterr().err
    assert main(["human", "import", str(fresh_mos_study)]) == 2
    assert f"{fresh_mos_study}: is a folder, not a CSV" in capsys.readouterr().err
    gone = fresh_mos_study / "gone.csv"
    assert main(["human", "import", str(gone)]) == 2
    assert f"{gone}: not found" in capsys.readouterr().err


def test_an_import_of_fewer_raters_does_not_silently_replace_the_table(fresh_mos_study, capsys):
    a = _write_mos_csv(fresh_mos_study, "alice", lambda r: "4")
    b = _write_mos_csv(fresh_mos_study, "bob", lambda r: "2")
    assert import_study([a, b])["analysis"]["raters"] == 2
    table = (fresh_mos_study / "table_mos.md").read_text()
    with pytest.raises(SheetError, match=r"imported.json: the study's current table holds rater\(s\) \['bob'\]"):
        import_study([a])
    assert (fresh_mos_study / "table_mos.md").read_text() == table          # kept
    assert import_study([a, b])["analysis"]["raters"] == 2                   # the same sheets again: fine
    assert main(["human", "import", str(a), "--replace"]) == 0              # asked for: replaced
    assert "1 rater(s)" in (fresh_mos_study / "table_mos.md").read_text()


def test_fewer_than_five_raters_warn_and_five_do_not(fresh_mos_study, capsys):
    one = _write_mos_csv(fresh_mos_study, "solo", lambda r: "3")
    res = import_study([one])
    assert res["warnings"] and "only 1 rater(s); the paper's MOS had 5" in res["warnings"][0]
    assert main(["human", "import", str(one)]) == 0
    assert "crt: warning: only 1 rater(s)" in capsys.readouterr().err
    five = [_write_mos_csv(fresh_mos_study, f"r{i}", lambda r, i=i: str(1 + (i + len(r.row_id)) % 5))
            for i in range(5)]
    assert import_study(five, replace=True)["warnings"] == []


def test_a_click_leaves_no_focus_that_rates_an_unseen_item_and_gaps_can_be_found(fresh_mos_study):
    """The silent mis-rating: after a mouse click the focus stayed on the clicked choice, so a later Space or Enter
    rated the next item unseen. Also: aria-pressed on the choices, and a skipped item is named and reachable."""
    sync_playwright = _browser()
    expect = _expect()
    n_rows = len(pd.read_csv(fresh_mos_study / "key.csv", dtype=str))
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS)
        try:
            page = browser.new_context(viewport={"width": 1366, "height": 768}).new_page()
            page.goto((fresh_mos_study / "page" / "index.html").resolve().as_uri())
            instructions = page.text_content("#instructions")
            assert "intelligibility" in instructions and "1 Very bad: cannot be understood" in instructions
            assert f"about {max(1, round(n_rows * 10 / 60))} minutes" in instructions
            assert "fetch the right object" not in instructions and "Below it" not in instructions
            page.fill("#rater", "clicker")
            page.keyboard.press("Enter")
            expect(page.locator("#progress")).to_contain_text("practice item")
            page.click(".choice[data-v='2']")                   # practice done by a click
            expect(page.locator("#progress")).to_have_text(f"item 1 of {n_rows} · 0 answered")
            page.keyboard.press("Enter")                        # the click left no focused choice behind
            expect(page.locator("#progress")).to_have_text(f"item 1 of {n_rows} · 0 answered")
            page.click(".choice[data-v='3']")                   # rates item 1, shows item 2
            expect(page.locator("#progress")).to_have_text(f"item 2 of {n_rows} · 1 answered")
            page.keyboard.press(" ")
            page.keyboard.press("Enter")
            expect(page.locator("#progress")).to_have_text(f"item 2 of {n_rows} · 1 answered")   # nothing rated
            page.keyboard.press("ArrowLeft")
            assert page.get_attribute(".choice[data-v='3']", "aria-pressed") == "true"
            assert page.get_attribute(".choice[data-v='4']", "aria-pressed") == "false"
            page.keyboard.press("ArrowRight")
            page.keyboard.press("ArrowRight")                   # skip item 2
            for k in range(3, n_rows + 1):
                page.keyboard.press("4")
            expect(page.locator("#notice")).to_contain_text(f"{n_rows - 1} of {n_rows} answered; not yet: item 2 ")
            expect(page.locator("#gap")).to_be_visible()
            page.click("#gap")
            expect(page.locator("#progress")).to_have_text(f"item 2 of {n_rows} · {n_rows - 1} answered")
            page.keyboard.press("5")
            expect(page.locator("#notice")).to_contain_text(f"All {n_rows} answered")
            expect(page.locator("#gap")).to_be_hidden()
            assert page.get_attribute("#progress", "aria-live") == "polite"
            assert "four bins" in page.get_attribute("#scene", "alt")
        finally:
            browser.close()


# (width, height, device scale) in CSS pixels; 683 x 384 at scale 2 is a 1366 x 768 desktop at 200% zoom
SCREENS = {"1366x768": (1366, 768, 1), "1280x720": (1280, 720, 1), "phone 412x915": (412, 915, 1),
           "200% zoom": (683, 384, 2)}


@pytest.mark.parametrize("screen", list(SCREENS))
def test_the_page_fits_every_screen_with_the_scene_shown(screen, fresh_mos_study, tmp_path):
    """The scene has a real width, nothing overflows sideways, and the sentence and every choice can be reached."""
    sync_playwright = _browser()
    expect = _expect()
    width, height, scale = SCREENS[screen]
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS)
        try:
            page = browser.new_context(viewport={"width": width, "height": height},
                                       device_scale_factor=scale).new_page()
            page.goto((fresh_mos_study / "page" / "index.html").resolve().as_uri())
            page.fill("#rater", "viewer")
            page.keyboard.press("Enter")
            expect(page.locator("#sentence")).not_to_be_empty()
            page.wait_for_function("document.getElementById('scene').complete && "
                                   "document.getElementById('scene').naturalWidth > 0")
            page.screenshot(path=str(tmp_path / f"{screen.replace(' ', '_')}.png"), full_page=True)
            assert page.evaluate("document.documentElement.scrollWidth") <= width
            scene = page.locator("#scene").bounding_box()
            assert scene is not None and scene["width"] >= min(300, 0.6 * width), scene
            for sel in ("#scene", "#sentence", ".choice[data-v='1']", ".choice[data-v='5']", "#next"):
                page.locator(sel).scroll_into_view_if_needed()
                box = page.locator(sel).bounding_box()
                assert box is not None and box["width"] > 0 and 0 <= box["x"] and box["x"] + box["width"] <= width, sel
        finally:
            browser.close()


def test_the_practice_item_comes_first_and_is_never_scored(fresh_mos_study, tmp_path):
    """One practice item (an object outside the sample) opens the study: its rating counts nowhere, the export
    holds only the study's rows, and after a reload the rater is not sent back to it."""
    sync_playwright = _browser()
    expect = _expect()
    study = _page_study(fresh_mos_study / "page" / "index.html")
    meta = json.loads((fresh_mos_study / "study.json").read_text())
    key = pd.read_csv(fresh_mos_study / "key.csv", dtype=str)
    assert meta["practice"] not in set(key["key"]) and study["practice"]["image"] == "images/practice.jpg"
    assert (fresh_mos_study / "page" / "images" / "practice.jpg").is_file()
    assert meta["practice"] not in (fresh_mos_study / "page" / "index.html").read_text()    # still blinded
    n_rows = len(key)
    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=CHROMIUM, headless=True, args=LAUNCH_ARGS)
        try:
            context = browser.new_context(viewport={"width": 1366, "height": 768}, accept_downloads=True)
            page = context.new_page()
            page.goto((fresh_mos_study / "page" / "index.html").resolve().as_uri())
            assert "one practice item, which is not scored" in page.text_content("#instructions")
            page.fill("#rater", "learner")
            page.keyboard.press("Enter")
            expect(page.locator("#sentence")).to_have_text(study["practice"]["sentence"])
            assert page.get_attribute("#work", "data-row") == "practice"
            expect(page.locator("#gap")).to_be_hidden()
            page.keyboard.press("ArrowLeft")                   # nothing before the practice
            expect(page.locator("#progress")).to_contain_text("practice item")
            page.keyboard.press("5")
            expect(page.locator("#notice")).to_contain_text(f"Practice done (not scored): item 1 of {n_rows}")
            expect(page.locator("#progress")).to_have_text(f"item 1 of {n_rows} · 0 answered")
            expect(page.locator("#practice-banner")).to_be_hidden()
            assert page.get_attribute(".choice[data-v='5']", "aria-pressed") == "false"
            page.keyboard.press("2")
            expect(page.locator("#progress")).to_have_text(f"item 2 of {n_rows} · 1 answered")
            _wait_until_stored(context, tmp_path, meta["id"], "learner", pos=1, answered=1)
            page.reload()
            expect(page.locator("#progress")).to_have_text(f"item 2 of {n_rows} · 1 answered")
            csv_path = _export_csv(page, tmp_path)
        finally:
            browser.close()
    exported = pd.read_csv(csv_path, dtype=str, keep_default_na=False)
    assert list(exported["row_id"]) == list(key["row_id"]) and (exported["rating"] != "").sum() == 1
    assert set(exported["rating"]) == {"", "2"}


def test_a_study_drawn_from_predictions_since_retrained_is_rebuilt_unless_someone_rated_it(tmp_path, runs):
    """study.json records the sha256 of each run's predictions.jsonl: the same predictions reuse the study, new
    ones (a rerun of the main job) rebuild it while nobody has rated it, and once raters' CSVs sit beside it a
    change is an error naming study.json rather than a key the answers no longer match."""
    import shutil as _shutil

    from crt_core.errors import UserError
    from crt_core.report.human.human_pages import STUDY_FILE, existing_study

    run = tmp_path / runs["crt"].name
    _shutil.copytree(runs["crt"], run)
    out = tmp_path / "errors-study"
    build_error_study(run, out, n=3, seed=0)
    assert existing_study(out, [run])["page"] == out / "page" / "index.html"
    assert existing_study(out) is not None                       # without runs: any study there is reused

    lines = (run / "predictions.jsonl").read_text().splitlines()
    first = json.loads(lines[0])
    first["prediction"] = "pick up the retrained sentence and put it in the box"
    (run / "predictions.jsonl").write_text("\n".join([json.dumps(first)] + lines[1:]) + "\n")
    assert existing_study(out, [run]) is None
    build_error_study(run, out, n=3, seed=0, overwrite=True)
    assert existing_study(out, [run]) is not None

    (run / "predictions.jsonl").write_text("\n".join(lines) + "\n")
    (out / "rater_a.csv").write_text("row_id,STE\n")
    with pytest.raises(UserError, match=f"{STUDY_FILE}: field 'predictions_sha256'.*1 rater CSV"):
        existing_study(out, [run])
