"""One HTML page for a batch of fills: a row per take, worst first, with its gap picture and a
link to its ``fill.json``; rejected takes first with their reason.

The page is self-contained and static: its table is written here, so it reads with JavaScript
off; a few lines of inline script (no network) let a reader re-sort it by any column. Pictures
and ``fill.json`` files are linked relative to the page, which lives in the output folder.
"""

from __future__ import annotations

import html
import json
import os
from collections.abc import Sequence
from pathlib import Path
from urllib.parse import quote

from mocap_core.io.files import atomic_write

REPORT_NAME = "report.html"
COLUMNS = (
    ("take", "take"),
    ("status", "status"),
    ("frames", "frames"),
    ("markers", "markers"),
    ("gaps", "gaps"),
    ("missing", "samples missing"),
    ("filled", "filled"),
    ("left", "left missing"),
    ("left_share", "left %"),
    ("std_max", "largest std (mm)"),
    ("model", "model"),
    ("method", "method"),
    ("picture", "gaps"),
)


def take_row(report_file: Path, folder: Path) -> dict:
    """A table row from one ``fill.json``, its links relative to ``folder``."""
    data = json.loads(Path(report_file).read_text())
    samples = max(int(data.get("frames") or 0) * int(data.get("markers") or 0), 1)
    largest = data.get("std_mm_max")
    if largest is None:  # older fill.json: the largest of its gaps
        values = [g["std_mm_max"] for g in data.get("gap_list", ()) if g.get("std_mm_max") is not None]
        largest = max(values, default=None)
    picture = Path(report_file).with_name(Path(report_file).name.removesuffix(".fill.json") + ".gaps.png")
    return {
        "take": data.get("take", Path(report_file).name),
        "status": "filled",
        "frames": data.get("frames"),
        "markers": data.get("markers"),
        "gaps": data.get("gaps"),
        "missing": data.get("samples_missing"),
        "filled": data.get("samples_filled"),
        "left": data.get("samples_left_missing"),
        "left_share": 100.0 * (data.get("samples_left_missing") or 0) / samples,
        "std_max": largest,
        "model": _model_name(data),
        "method": data.get("method"),
        "note": data.get("note") or "",
        "report_link": _relative(report_file, folder),
        "picture_link": _relative(picture, folder) if picture.is_file() else None,
    }


def rejected_row(entry: dict) -> dict:
    return {"take": str(entry.get("file")), "status": "rejected", "note": str(entry.get("reason", ""))}


def worst_first(rows: list[dict]) -> list[dict]:
    """Rejected takes, then by the share of samples left missing, the largest std and the
    samples missing, each largest first."""

    def key(row: dict) -> tuple:
        if row["status"] == "rejected":
            return (0, 0.0, 0.0, 0, row["take"])
        return (1, -row["left_share"], -(row["std_max"] or 0.0), -(row["missing"] or 0), row["take"])

    return sorted(rows, key=key)


def batch_report_html(rows: list[dict], title: str = "mocap-fill batch report") -> str:
    rows = worst_first(rows)
    n_rejected = sum(r["status"] == "rejected" for r in rows)
    filled = [r for r in rows if r["status"] != "rejected"]
    summary = (
        f"{len(rows)} takes: {len(filled)} filled, {n_rejected} rejected; "
        f"{sum(r['filled'] or 0 for r in filled):,} samples filled, "
        f"{sum(r['left'] or 0 for r in filled):,} left missing. Worst take first."
    )
    head = "".join(f'<th data-key="{key}">{html.escape(name)}</th>' for key, name in COLUMNS)
    body = "\n".join(_row_html(r) for r in rows)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>{html.escape(title)}</title>
<style>
body {{ font-family: sans-serif; margin: 1em; }}
table {{ border-collapse: collapse; }}
th, td {{ border: 1px solid #bbb; padding: 3px 6px; vertical-align: top; }}
th {{ background: #eee; cursor: pointer; }}
td.num {{ text-align: right; }}
tr.rejected td {{ background: #fde0dc; }}
td.note {{ max-width: 28em; font-size: 90%; }}
img {{ width: 360px; }}
</style></head><body>
<h1>{html.escape(title)}</h1>
<p id="summary">{html.escape(summary)}</p>
<table id="takes"><thead><tr>{head}<th>note</th></tr></thead>
<tbody>
{body}
</tbody></table>
<script>
// Click a heading to sort by it (again to reverse); the page is complete without this.
document.querySelectorAll("#takes th").forEach(function (th, column) {{
  th.addEventListener("click", function () {{
    var body = document.querySelector("#takes tbody"), rows = Array.from(body.rows);
    var down = th.dataset.down !== "1"; th.dataset.down = down ? "1" : "0";
    rows.sort(function (a, b) {{
      var x = a.cells[column].dataset.sort || a.cells[column].textContent;
      var y = b.cells[column].dataset.sort || b.cells[column].textContent;
      var nx = parseFloat(x), ny = parseFloat(y);
      var order = (isNaN(nx) || isNaN(ny)) ? x.localeCompare(y) : nx - ny;
      return down ? -order : order;
    }});
    rows.forEach(function (row) {{ body.appendChild(row); }});
  }});
}});
</script>
</body></html>
"""


def _row_html(row: dict) -> str:
    if row["status"] == "rejected":
        cells = [f"<td>{html.escape(row['take'])}</td>", "<td>rejected</td>"]
        cells += ["<td></td>"] * (len(COLUMNS) - 2)
        cells.append(f'<td class="note">{html.escape(row["note"])}</td>')
        return '<tr class="rejected">' + "".join(cells) + "</tr>"
    cells = [
        f'<td><a href="{html.escape(quote(row["report_link"]))}">{html.escape(row["take"])}</a></td>',
        "<td>filled</td>",
    ]
    for key in ("frames", "markers", "gaps", "missing", "filled", "left"):
        value = row[key]
        cells.append(f'<td class="num">{"" if value is None else f"{value:,}"}</td>')
    cells.append(f'<td class="num" data-sort="{row["left_share"]:.6f}">{row["left_share"]:.2f}</td>')
    std = row["std_max"]
    cells.append(
        f'<td class="num" data-sort="{std if std is not None else -1}">{"" if std is None else f"{std:.1f}"}</td>'
    )
    cells.append(f"<td>{html.escape(str(row['model']))}</td><td>{html.escape(str(row['method']))}</td>")
    if row["picture_link"]:
        link = html.escape(quote(row["picture_link"]))
        cells.append(f'<td><a href="{link}"><img src="{link}" alt="gaps of {html.escape(row["take"])}"></a></td>')
    else:
        cells.append("<td></td>")
    cells.append(f'<td class="note">{html.escape(row["note"])}</td>')
    return "<tr>" + "".join(cells) + "</tr>"


def write_batch_report(
    folder: str | Path, reports: Sequence[Path], rejected: Sequence[dict] = (), title: str = "mocap-fill batch report"
) -> Path:
    """Write ``folder/report.html`` from the ``fill.json`` files of the batch and its rejected
    takes ({"file", "reason"})."""
    folder = Path(folder)
    rows = [take_row(Path(p), folder) for p in reports] + [rejected_row(e) for e in rejected]
    text = batch_report_html(rows, title)
    target = folder / REPORT_NAME
    atomic_write(target, lambda tmp: tmp.write_text(text, encoding="utf-8"))
    return target


def _model_name(data: dict) -> str:
    model = data.get("model")
    if isinstance(model, dict) and model.get("path"):
        return f"{Path(model['path']).name} ({str(model.get('sha256', ''))[:12]})"
    if data.get("model_version") not in (None, "none"):
        return f"{data.get('marker_set', '')} {data['model_version']}".strip()
    return "none"


def _relative(path: Path, folder: Path) -> str:
    return Path(os.path.relpath(Path(path).resolve(), Path(folder).resolve())).as_posix()
