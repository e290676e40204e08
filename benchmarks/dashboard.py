"""The benchmark dashboard: one static HTML page of the ratios that matter, over the commits.

Run::

    pytest benchmarks -m quick --benchmark-json=out/quick.json
    python benchmarks/dashboard.py out/quick.json benchmarks/results/fidelity_*.json \\
        --out out/dashboard

writes ``out/dashboard/index.html``: no server, no external assets (the charts
are inline SVG). The RESULTS files are the latest run; every JSON file in
``--history`` (``benchmarks/results/history/`` by default) is an earlier run,
placed by its date and labelled by its commit. Two kinds of file are read:

- **pytest-benchmark JSON** (``benchmarks``, ``commit_info``, ``datetime``):
  in each group, every benchmark's median time over the median time of the
  group's reference: the memory floor (a name with ``floor``), else
  pytreegrav (``pytreegrav``), else the rebuild from scratch
  (``rebuild_same_subdivision``). A group without a reference is listed, not
  plotted.
- **fidelity JSON** (``benchmarks/fidelity.py``: ``meta``, ``error_run``,
  ``speed_run``, ``errors``): per SLOD arm the speed-up over full detail
  (``speedup_step``, at the speed size when there is one) and its error
  (``pos_rms``) beside the baselines' (``frozen``, ``ballistic``, ``floor``);
  plotted are the speed-ups and each arm's error over the ballistic
  baseline's.

Only ratios are compared between runs: the machines are shared, so absolute
times of different runs do not compare. The latest run is drawn larger, with a
black ring, and named in bold under the axis.
"""

from __future__ import annotations

import argparse
import glob
import html
import json
import math
import os
import sys

REFERENCES = ("floor", "pytreegrav", "rebuild_same_subdivision")
COLOURS = ("#1f77b4", "#d62728", "#2ca02c", "#9467bd", "#ff7f0e", "#8c564b", "#e377c2",
           "#7f7f7f", "#bcbd22", "#17becf", "#000080", "#808000")
BASELINES = ("frozen", "ballistic", "floor")


# -- reading ---------------------------------------------------------------------
def load(path) -> dict:
    """Read one results file into a run.

    Parameters
    ----------
    path : str
        A pytest-benchmark JSON or a ``benchmarks/fidelity.py`` JSON.

    Returns
    -------
    dict
        ``kind`` ("pytest-benchmark" or "fidelity"), ``path``, ``commit``,
        ``date`` (ISO 8601), ``load`` (list or None), ``threads``, and
        ``ratios``: ``{section: {series: value}}``, with, for fidelity files,
        ``table`` (rows for the latest-run table).

    Raises
    ------
    ValueError
        When the file is not JSON or is neither kind.
    """
    try:
        with open(path) as f:
            d = json.load(f)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{path}: not valid JSON: {exc}") from None
    if not isinstance(d, dict):
        raise ValueError(f"{path}: not a results file (a JSON object was expected)")
    if "benchmarks" in d and "commit_info" in d:
        return _load_pytest_benchmark(path, d)
    if "error_run" in d and "meta" in d and "errors" in d:
        return _load_fidelity(path, d)
    raise ValueError(f"{path}: neither a pytest-benchmark JSON (benchmarks, commit_info) nor a "
                     f"fidelity JSON (meta, error_run, errors)")


def _reference(names):
    for pattern in REFERENCES:
        hits = [n for n in names if pattern in n]
        if hits:
            return hits[0]
    return None


def _load_pytest_benchmark(path, d):
    groups = {}
    for b in d["benchmarks"]:
        groups.setdefault(b.get("group") or b["name"], {})[b["name"]] = float(b["stats"]["median"])
    ratios, refs = {}, {}
    for g, times in groups.items():
        ref = _reference(list(times))
        refs[g] = ref
        if ref is None or not times[ref] > 0:
            ratios[g] = {}
            continue
        ratios[g] = {n: t / times[ref] for n, t in times.items() if n != ref}
    extra = d.get("slodpy") or {}
    return {"kind": "pytest-benchmark", "path": path, "commit": d["commit_info"].get("id") or "?",
            "date": d.get("datetime") or "", "load": extra.get("load"),
            "threads": extra.get("threads"), "ratios": ratios, "references": refs,
            "medians": groups}


def _load_fidelity(path, d):
    meta = d["meta"]
    scene = meta.get("scene", "?")
    err = d["errors"]
    speed = d.get("speed_run") or d["error_run"]
    arms = [a for a in d["error_run"]["arms"] if a != "full"]
    ball = (err.get("ballistic") or {}).get("pos_rms")
    sp, er = {}, {}
    table = []
    for a in arms:
        s = speed["arms"].get(a, {}).get("speedup_step")
        e = (err.get(a) or {}).get("pos_rms")
        if s is not None:
            sp[a] = float(s)
        if e is not None and ball:
            er[a] = float(e) / float(ball)
        table.append({"arm": a, "speedup_error_n": d["error_run"]["arms"][a].get("speedup_step"),
                      "speedup_speed_n": s, "pos_rms": e,
                      "density_l1": (err.get(a) or {}).get("density_l1")})
    for b in BASELINES:
        if b in err:
            table.append({"arm": f"baseline: {b}", "speedup_error_n": None,
                          "speedup_speed_n": None, "pos_rms": err[b].get("pos_rms"),
                          "density_l1": err[b].get("density_l1")})
    return {"kind": "fidelity", "path": path, "commit": meta.get("commit") or "?",
            "date": meta.get("date") or "", "load": meta.get("load_before"),
            "threads": meta.get("threads"),
            "ratios": {f"{scene}: SLOD speed-up over full detail (n={speed['n']:,})": sp,
                       f"{scene}: position RMS error / ballistic baseline's": er},
            "table": table, "scene": scene, "n_error": d["error_run"]["n"],
            "n_speed": speed["n"]}


# -- drawing ---------------------------------------------------------------------
def _fmt(v, digits=3):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "–"
    return f"{v:.{digits}g}"


def svg_chart(points, series, *, width=760, height=300, ylabel="ratio") -> str:
    """An inline SVG line chart of ratios over runs, the last run highlighted.

    Parameters
    ----------
    points : list of str
        The runs' labels (short commits), oldest first; the last is the latest.
    series : dict of str to list of float or None
        Per series, one value per run (None where the run lacks it).
    width, height : int
        Pixels.
    ylabel : str

    Returns
    -------
    str
        An ``<svg>`` element (log y axis when every value is > 0).
    """
    vals = [v for s in series.values() for v in s if v is not None and math.isfinite(v)]
    if not vals:
        return "<p>(no values to plot)</p>"
    log = min(vals) > 0
    f = (lambda v: math.log10(v)) if log else (lambda v: v)
    lo, hi = f(min(vals)), f(max(vals))
    if hi - lo < 1e-9:
        lo, hi = lo - 0.5, hi + 0.5
    pad = 0.06 * (hi - lo)
    lo, hi = lo - pad, hi + pad
    left, right, top, bottom = 64, 250, 12, 46
    pw, ph = width - left - right, height - top - bottom
    n = len(points)

    def x(i):
        return left + (pw * (i + 0.5) / n)

    def y(v):
        return top + ph * (1 - (f(v) - lo) / (hi - lo))

    out = [f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
           f'viewBox="0 0 {width} {height}" font-family="sans-serif" font-size="11">',
           f'<rect x="{left}" y="{top}" width="{pw}" height="{ph}" fill="#fafafa" '
           f'stroke="#999"/>']
    # y ticks: decades (log) or 5 even steps
    if log:
        decades = [10.0 ** k for k in range(math.floor(lo), math.ceil(hi) + 1)]
        ticks = [t for t in decades if lo <= math.log10(t) <= hi]
        if len(ticks) < 3:   # less than two decades: 1, 2, 5 of each
            ticks = sorted(t * m for t in decades for m in (1, 2, 5)
                           if lo <= math.log10(t * m) <= hi)
    else:
        ticks = [lo + (hi - lo) * k / 4 for k in range(5)]
    for t in ticks:
        yy = y(t)
        out.append(f'<line x1="{left}" x2="{left + pw}" y1="{yy:.1f}" y2="{yy:.1f}" '
                   f'stroke="#ddd"/><text x="{left - 4}" y="{yy + 4:.1f}" '
                   f'text-anchor="end">{_fmt(t, 2)}</text>')
    for i, p in enumerate(points):
        weight = ' font-weight="bold"' if i == n - 1 else ""
        out.append(f'<text x="{x(i):.1f}" y="{top + ph + 14}" text-anchor="middle"{weight}>'
                   f'{html.escape(p)}</text>')
    out.append(f'<text x="{left + pw / 2}" y="{height - 6}" text-anchor="middle">'
               f'commit (oldest to latest; latest in bold)</text>')
    out.append(f'<text transform="translate(14,{top + ph / 2}) rotate(-90)" '
               f'text-anchor="middle">{html.escape(ylabel)}{" (log)" if log else ""}</text>')
    for k, (name, vs) in enumerate(series.items()):
        c = COLOURS[k % len(COLOURS)]
        pts = [(x(i), y(v)) for i, v in enumerate(vs) if v is not None and math.isfinite(v)]
        if len(pts) > 1:
            out.append('<polyline fill="none" stroke="{}" stroke-width="1.5" points="{}"/>'.format(
                c, " ".join(f"{a:.1f},{b:.1f}" for a, b in pts)))
        for i, v in enumerate(vs):
            if v is None or not math.isfinite(v):
                continue
            if i == n - 1:
                out.append(f'<circle cx="{x(i):.1f}" cy="{y(v):.1f}" r="5.5" fill="{c}" '
                           f'stroke="black" stroke-width="2"><title>{html.escape(name)}: '
                           f'{_fmt(v)} (latest)</title></circle>')
            else:
                out.append(f'<circle cx="{x(i):.1f}" cy="{y(v):.1f}" r="3" fill="{c}">'
                           f'<title>{html.escape(name)}: {_fmt(v)}</title></circle>')
        ly = top + 12 + 14 * k
        last = vs[-1] if vs else None
        out.append(f'<rect x="{left + pw + 10}" y="{ly - 8}" width="10" height="10" '
                   f'fill="{c}"/><text x="{left + pw + 24}" y="{ly + 1}">'
                   f'{html.escape(_short(name))} = {_fmt(last)}</text>')
    out.append("</svg>")
    return "\n".join(out)


def _short(name, limit=30):
    name = name.removeprefix("test_")
    return name if len(name) <= limit else name[:limit - 1] + "…"


# -- the page --------------------------------------------------------------------
def _order(runs):
    return sorted(runs, key=lambda r: r["date"])


def build(results, history_files) -> str:
    """The dashboard's HTML.

    Parameters
    ----------
    results : list of dict
        The latest run's files, as returned by :func:`load`.
    history_files : list of dict
        Earlier runs, as returned by :func:`load`.

    Returns
    -------
    str
        A complete HTML document with inline SVG charts.
    """
    # a history file that is the latest run itself (same file, or a copy of it) is left out
    latest = {os.path.abspath(r["path"]) for r in results} | {(r["commit"], r["date"])
                                                               for r in results}
    history = [h for h in history_files if os.path.abspath(h["path"]) not in latest
               and (h["commit"], h["date"]) not in latest]
    body = []
    for r in results:
        for section, ratios in r["ratios"].items():
            past = [h for h in _order(history) if h["kind"] == r["kind"]
                    and section in h["ratios"]]
            labels = [h["commit"][:7] for h in past] + [r["commit"][:7]]
            names = list(ratios)
            series = {nm: [h["ratios"][section].get(nm) for h in past] + [ratios[nm]]
                      for nm in names}
            body.append(f"<h2>{html.escape(section)}</h2>")
            if r["kind"] == "pytest-benchmark":
                ref = r["references"].get(section)
                if ref is None:
                    body.append("<p>No reference benchmark in this group (no floor, pytreegrav "
                                "or rebuild): medians only.</p>")
                    body.append(_median_table(r["medians"][section]))
                    continue
                body.append(f"<p>Median time of each benchmark ÷ median time of "
                            f"<code>{html.escape(ref)}</code>, in the same run.</p>")
                ylabel = f"time / {_short(ref, 24)}"
            else:
                ylabel = "speed-up" if "speed-up" in section else "error / ballistic's"
            body.append(_ratio_table(names, series, labels))
            body.append(svg_chart(labels, series, ylabel=ylabel))
        if r["kind"] == "fidelity":
            body.append(_fidelity_table(r))
    runs = "".join(
        f"<li><code>{html.escape(os.path.basename(r['path']))}</code>: commit "
        f"<code>{html.escape(r['commit'][:12])}</code>, {html.escape(r['date'])}, load "
        f"{html.escape(', '.join(_fmt(v, 2) for v in r['load']) if r['load'] else '?')}, "
        f"threads {r['threads'] if r['threads'] is not None else '?'}</li>" for r in results)
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><title>slodpy benchmark dashboard</title>
<style>
body {{ font-family: sans-serif; max-width: 1000px; margin: 1em auto; color: #222; }}
table {{ border-collapse: collapse; margin: 0.5em 0; font-size: 13px; }}
td, th {{ border: 1px solid #ccc; padding: 2px 8px; text-align: right; }}
td:first-child, th:first-child {{ text-align: left; }}
h2 {{ font-size: 17px; margin-top: 1.6em; border-bottom: 1px solid #ddd; }}
</style></head><body>
<h1>slodpy benchmark dashboard</h1>
<p>Ratios within one run, compared between runs (the machines are shared, so absolute times
are not). {len(history)} earlier runs from the history; the latest run:</p>
<ul>{runs}</ul>
{"".join(body)}
</body></html>
"""


def _ratio_table(names, series, labels):
    rows = ["<table><tr><th>benchmark</th><th>latest</th><th>previous</th><th>change</th>"
            "</tr>"]
    for nm in names:
        vs = series[nm]
        prev = next((v for v in reversed(vs[:-1]) if v is not None), None)
        change = f"{100 * (vs[-1] / prev - 1):+.0f}%" if prev else "–"
        rows.append(f"<tr><td>{html.escape(nm)}</td><td>{_fmt(vs[-1])}</td>"
                    f"<td>{_fmt(prev)}</td><td>{change}</td></tr>")
    rows.append("</table>")
    return "".join(rows)


def _median_table(times):
    rows = ["<table><tr><th>benchmark</th><th>median (ms)</th></tr>"]
    rows += [f"<tr><td>{html.escape(n)}</td><td>{_fmt(1e3 * t)}</td></tr>"
             for n, t in times.items()]
    return "".join(rows) + "</table>"


def _fidelity_table(r):
    rows = [f"<h2>{html.escape(r['scene'])}: the latest run, SLOD beside the baselines</h2>",
            f"<p>Errors at n = {r['n_error']:,} against full detail; speed-ups at "
            f"n = {r['n_error']:,} and n = {r['n_speed']:,}.</p>",
            "<table><tr><th>arm</th><th>speed-up (error n)</th><th>speed-up (speed n)</th>"
            "<th>pos_rms</th><th>density_l1</th></tr>"]
    for t in r["table"]:
        rows.append(f"<tr><td>{html.escape(t['arm'])}</td><td>{_fmt(t['speedup_error_n'])}</td>"
                    f"<td>{_fmt(t['speedup_speed_n'])}</td><td>{_fmt(t['pos_rms'])}</td>"
                    f"<td>{_fmt(t['density_l1'])}</td></tr>")
    return "".join(rows) + "</table>"


def main(argv=None) -> int:
    """Command line: ``python benchmarks/dashboard.py RESULTS... --out DIR [--history DIR]``."""
    here = os.path.dirname(os.path.abspath(__file__))
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("results", nargs="+", metavar="RESULTS",
                   help="the latest run's JSON files (pytest-benchmark or fidelity)")
    p.add_argument("--out", required=True, metavar="DIR", help="writes DIR/index.html")
    p.add_argument("--history", default=os.path.join(here, "results", "history"), metavar="DIR",
                   help="earlier runs' JSON files (default: benchmarks/results/history)")
    args = p.parse_args(argv)
    try:
        results = [load(f) for f in args.results]
        hist_files = sorted(glob.glob(os.path.join(args.history, "*.json")))
        history = [load(f) for f in hist_files]
    except (ValueError, OSError) as exc:
        print(f"dashboard: error: {exc}", file=sys.stderr)
        return 2
    os.makedirs(args.out, exist_ok=True)
    page = os.path.join(args.out, "index.html")
    with open(page, "w", encoding="utf-8") as f:
        f.write(build(results, history))
    print(f"{page}: {len(results)} results files, {len(history)} history files")
    return 0


if __name__ == "__main__":
    sys.exit(main())
