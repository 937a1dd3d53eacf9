"""report.html: one row per take, worst first, rejected takes with their reason, each row
linking its fill.json and gap picture; static (readable without JavaScript) and self-contained."""

from __future__ import annotations

import json
from html.parser import HTMLParser
from pathlib import Path
from urllib.parse import unquote

import numpy as np

from mocap_core import CMU41, read_take
from mocap_fill.cli import main
from tests.conftest import SAMPLES


class ReportParser(HTMLParser):
    """The rows of the report's table: each cell's text, and the links and images of the row;
    also every address the page would fetch."""

    def __init__(self) -> None:
        super().__init__()
        self.rows: list[dict] = []
        self.fetched: list[str] = []
        self._in_body = False
        self._cell: list[str] | None = None

    def handle_starttag(self, tag, attrs):
        attrs = dict(attrs)
        if tag == "tbody":
            self._in_body = True
        elif tag == "tr" and self._in_body:
            self.rows.append({"class": attrs.get("class", ""), "cells": [], "links": [], "images": []})
        elif tag == "td" and self.rows and self._in_body:
            self._cell = []
        elif tag == "a" and self._in_body:
            self.rows[-1]["links"].append(unquote(attrs["href"]))
        elif tag == "img" and self._in_body:
            self.rows[-1]["images"].append(unquote(attrs["src"]))
        for key in ("src", "href"):
            if key in attrs and tag in ("img", "script", "link", "iframe"):
                self.fetched.append(attrs[key])

    def handle_endtag(self, tag):
        if tag == "td" and self._cell is not None:
            self.rows[-1]["cells"].append("".join(self._cell).strip())
            self._cell = None
        elif tag == "tbody":
            self._in_body = False

    def handle_data(self, data):
        if self._cell is not None:
            self._cell.append(data)


def parse_report(path: Path) -> ReportParser:
    parser = ReportParser()
    parser.feed(path.read_text(encoding="utf-8"))
    return parser


def check_report_against_outputs(folder: Path, expected_filled: set[str], expected_rejected: set[str]) -> list[dict]:
    """Every filled take has a row whose links are its fill.json and gap picture (both present
    and about this take) and whose numbers are its fill.json's; rejected takes come first."""
    parsed = parse_report(folder / "report.html")
    assert all(not address.startswith(("http:", "https:", "//")) for address in parsed.fetched)
    rejected = [r for r in parsed.rows if r["class"] == "rejected"]
    filled = [r for r in parsed.rows if r["class"] != "rejected"]
    assert parsed.rows[: len(rejected)] == rejected
    assert {r["cells"][0] for r in rejected} == expected_rejected
    assert all(r["cells"][-1] for r in rejected)  # a reason
    seen = set()
    for row in filled:
        report_link = next(link for link in row["links"] if link.endswith(".fill.json"))
        data = json.loads((folder / report_link).read_text())
        assert row["cells"][0] == data["take"]
        assert row["cells"][2] == f"{data['frames']:,}" and row["cells"][7] == f"{data['samples_left_missing']:,}"
        assert row["images"] == [report_link.removesuffix(".fill.json") + ".gaps.png"]
        assert (folder / row["images"][0]).is_file()
        seen.add(report_link)
    assert seen == expected_filled
    left_shares = [float(r["cells"][8]) for r in filled]
    assert left_shares == sorted(left_shares, reverse=True)  # worst first
    return parsed.rows


def test_fill_report_lists_every_take_worst_first(tmp_path, capsys):
    from mocap_core.io.c3d import write_filled_c3d

    take = read_take(SAMPLES / "85_02.c3d", CMU41)
    removed = np.zeros(take.observed.shape, dtype=bool)
    removed[200:440, CMU41.index("LWRA")] = True
    removed[:, CMU41.index("RTOE")] = True  # never seen: trial-pca leaves it
    inbox = tmp_path / "in"
    inbox.mkdir()
    write_filled_c3d(SAMPLES / "85_02.c3d", take.with_missing(removed), inbox / "cut.c3d")
    (inbox / "broken.c3d").write_bytes(b"\x02\x50" + b"\x00" * 100)
    out = tmp_path / "out"
    inputs = [str(SAMPLES / "02_05.c3d"), str(inbox / "cut.c3d"), str(inbox / "broken.c3d")]
    code = main(["fill", *inputs, "--out", str(out), "--method", "trial-pca", "--marker-set", "cmu41", "--report"])
    assert code == 1
    rows = check_report_against_outputs(out, {"02_05.fill.json", "cut.fill.json"}, {str(inbox / "broken.c3d")})
    assert [r["cells"][0] for r in rows] == [str(inbox / "broken.c3d"), "cut.c3d", "02_05.c3d"]
    assert "truncated" in rows[0]["cells"][-1]
    assert rows[1]["cells"][7] == "810"  # RTOE, every frame
    assert json.loads((out / "cut.fill.json").read_text())["samples_left_missing"] == 810


def test_no_report_without_the_option(tmp_path):
    assert main(["fill", str(SAMPLES / "85_02.c3d"), "--out", str(tmp_path), "--method", "linear"]) == 0
    assert not (tmp_path / "report.html").exists()
