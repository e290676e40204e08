"""Every number the docs quote is found in a results file the docs name.

The convention (stated for writers in docs/benchmarks.md, "How the numbers
are checked"), applied to README.md and docs/*.md:

- Results files are named by path: ``benchmarks/results/NAME.json`` or
  ``paper_figures/data/NAME.json`` (a glob such as
  ``benchmarks/results/fidelity_*.json`` names every file it matches), in
  prose, in inline code or in a fenced command.
- A number is looked up in the files named in its own block (a paragraph,
  a list item, a table, a fenced block); if its block names none, in the
  files named last before it in its section (a heading and the text up to
  the next heading); if its section names none before it, in the files named
  in the sections enclosing it (the headings of a higher level above it).
- A *quoted number* is a measurement written in the prose or in a table:
  a number with a decimal point (``16.9``, ``0.0101``, ``1.4e-8``), a number
  with a negative exponent (``2e-9``), or an integer written as a ratio or a
  percentage (``37x``, ``28 %``). It matches a value of the file when the
  value rounds to it at the precision shown (``16.9x`` matches 16.87); a
  ``%`` also matches the fraction (``0.137 %``: 0.00137), ``ms``, ``us``,
  ``ns`` match seconds and ``mm`` metres. In a list or a range the last
  number's unit is every number's (``2.4 / 4.5 / 3.3 %``, ``0.74-0.78x``), and
  in a table a column whose header names a unit (``maintain ms``) gives it to
  the numbers of its cells written without one.
- Not measurements, hence not checked: anything in code (inline or fenced:
  commands, settings, defaults, tolerances and thresholds a test asserts,
  figures cited from the literature: the writer puts them in backticks),
  headings, link targets, other integers (sizes, counts, seeds, steps,
  dates, issue numbers, years, ``1e6``), parameters written ``NAME=value`` or
  ``NAME = value``, thresholds written after ``<=``, ``>=``, ``<``, ``>``, "at
  least" or "at most", and digits inside a word or a path (``x86-64``,
  ``fidelity_galaxy``, a commit hash).
- The values of a file are every number in it (numbers inside its strings
  too; not the raw series, numeric lists of more than ``RAW_SERIES``
  values, whose samples would match almost any number) and, for the kinds
  of file the benchmark dashboard reads (pytest-benchmark and
  ``benchmarks/fidelity.py`` JSON), the ratios the dashboard derives from
  them (``benchmarks/dashboard.py``: each median over its group's
  reference, each error over the ballistic baseline's). Any other derived
  number (a ratio of two quoted values, a difference) is not backed: quote
  the two values instead.

The check finds a number that is in none of the named files; it cannot tell
a number that happens to equal another value of the same file at the
precision shown (the smaller the files named next to a number, the sharper
the check).
"""

from __future__ import annotations

import glob
import importlib.util
import json
import math
import re
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
DOCS = sorted((ROOT / "docs").glob("*.md")) + [ROOT / "README.md"]
DASHBOARD = ROOT / "benchmarks" / "dashboard.py"

FILE_RE = re.compile(r"(?:benchmarks/results|paper_figures/data)/[\w./*-]+?\.json")
HEADING_RE = re.compile(r"^(#{1,6})\s")
FENCE_RE = re.compile(r"^\s*(```|~~~)")
# a number, then an optional unit or ratio sign
NUMBER_RE = re.compile(
    r"(?P<num>\d+(?:\.\d+)?(?:[eE][-+]?\d+)?)"
    r"(?P<unit>\s?(?:x|%|ms|us|µs|ns|mm)(?![A-Za-z0-9_]))?"
)
#: numeric lists longer than this are raw series (samples, histograms, per-round times)
RAW_SERIES = 64
THRESHOLD_RE = re.compile(r"(?:<=|>=|≤|≥|<|>|\bat least|\bat most)\s*$")
PARAM_RE = re.compile(r"[A-Za-z_][\w]*\s?=\s?$")
SCALES = {"": (1.0,), "x": (1.0,), "%": (1.0, 100.0), "ms": (1.0, 1e3), "us": (1.0, 1e6),
          "µs": (1.0, 1e6), "ns": (1.0, 1e9), "mm": (1.0, 1e3)}


def _strip_inline(line: str) -> str:
    """Blank out inline code, link targets and HTML comments (kept length)."""
    def blank(m):
        return " " * len(m.group(0))
    line = re.sub(r"`[^`]*`", blank, line)
    line = re.sub(r"\]\([^)]*\)", blank, line)
    line = re.sub(r"<!--.*?-->", blank, line)
    return line


def quoted_numbers(line: str, default_unit: str = "") -> list[tuple[str, str]]:
    """The measurements quoted in one line of prose or table.

    Parameters
    ----------
    line : str
        One Markdown line outside code fences and headings.
    default_unit : str
        The unit of a number written without one (a table column's unit).

    Returns
    -------
    list of (str, str)
        Each number as written and its unit (``""``, ``"x"``, ``"%"``,
        ``"ms"``, ``"us"``, ``"ns"``), in order.
    """
    text = _strip_inline(line)
    found = []
    for m in NUMBER_RE.finditer(text):
        start = m.start()
        before = text[:start]
        if before and (before[-1].isalnum() or before[-1] in "_./\\#:" or
                       (before[-1] == "-" and len(before) > 1 and before[-2].isalpha())):
            continue
        after = text[m.end("num"):m.end("num") + 1]
        unit = (m.group("unit") or "").strip() or default_unit
        if not m.group("unit") and after and (after.isalpha() or after in "_/:"):
            continue                              # part of a word, a path, a time
        if not unit and after == "-" and text[m.end("num") + 1:m.end("num") + 2].isalpha():
            continue
        if THRESHOLD_RE.search(before) or PARAM_RE.search(before):
            continue
        num = m.group("num")
        mantissa, _, exponent = num.lower().partition("e")
        measured = "." in mantissa or exponent.startswith("-") or unit in ("x", "%")
        if not measured:
            continue
        found.append([num, unit, m.start(), m.end()])
    # a range or a list such as 0.74-0.78x or 2.4 / 4.5 / 3.3 %: the last one's unit is theirs
    for a, b in reversed(list(zip(found, found[1:], strict=False))):
        if not a[1] and b[1] and re.fullmatch(r"\s?[-–/]\s?", text[a[3]:b[2]]):
            a[1] = b[1]
    return [(num, unit) for num, unit, _, _ in found]


UNIT_WORD_RE = re.compile(r"(?<![A-Za-z])(ms|us|µs|ns|mm|%)(?![A-Za-z])")


def table_units(body):
    """Split table rows into cells, each with its column's unit.

    A table column whose header names a unit (``ms``, ``us``, ``ns``, ``%``)
    gives that unit to the numbers of its cells written without one.

    Parameters
    ----------
    body : list of (int, str)
        A section's (line number, line) pairs.

    Yields
    ------
    (int, str, str)
        Line number, a line or a table cell, and its default unit.
    """
    header = None
    for k, (lineno, line) in enumerate(body):
        if not line.lstrip().startswith("|"):
            header = None
            yield lineno, line, ""
            continue
        cells = line.strip().strip("|").split("|")
        if re.fullmatch(r"[\s|:-]+", line):
            continue                              # the separator row
        nxt = body[k + 1][1] if k + 1 < len(body) else ""
        if header is None and re.fullmatch(r"\s*\|[\s|:-]+", nxt):
            header = [(UNIT_WORD_RE.findall(_strip_inline(c)) or [""])[-1] for c in cells]
            yield lineno, line, ""                # the header row itself: numbers as written
            continue
        for j, cell in enumerate(cells):
            yield lineno, cell, header[j] if header and j < len(header) else ""


def sections(text: str):
    """Split Markdown into sections, and each section into blocks.

    A block is a paragraph, a list item's run of lines, a table or a fenced
    code block (blocks end at blank lines, fences and headings).

    Parameters
    ----------
    text : str
        A Markdown document.

    Yields
    ------
    (str, list of (list of (int, str), set of str), set of str)
        The section's heading; its blocks, each with its (line number, line)
        pairs outside code and the results-file patterns it names; and the
        patterns named in the sections enclosing it.
    """
    stack = [["(top)", 0, [[[], set()]]]]         # open sections, innermost last
    fenced = False

    def emit():
        heading, _level, blocks = stack[-1]
        inherited = set().union(*[b[1] for sec in stack[:-1] for b in sec[2]])
        return heading, [(lines, files) for lines, files in blocks if lines or files], inherited

    def new_block():
        stack[-1][2].append([[], set()])

    for i, line in enumerate(text.splitlines(), 1):
        if FENCE_RE.match(line):
            if not fenced:
                new_block()
            stack[-1][2][-1][1].update(FILE_RE.findall(line))
            fenced = not fenced
            if not fenced:
                new_block()
            continue
        if fenced:
            stack[-1][2][-1][1].update(FILE_RE.findall(line))
            continue
        m = HEADING_RE.match(line)
        if m:
            yield emit()
            level = len(m.group(1))
            while stack[-1][1] >= level:
                stack.pop()
            stack.append([line.strip(), level, [[[], set()]]])
            continue
        if not line.strip():
            new_block()
            continue
        stack[-1][2][-1][0].append((i, line))
        stack[-1][2][-1][1].update(FILE_RE.findall(line))
    yield emit()


def _load_dashboard():
    if not DASHBOARD.exists():
        return None
    spec = importlib.util.spec_from_file_location("slodpy_dashboard_docs", DASHBOARD)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_VALUES: dict[str, list[float]] = {}


def file_values(path: str) -> list[float]:
    """Every number a results file holds (see the module's docstring).

    Parameters
    ----------
    path : str
        A JSON results file.

    Returns
    -------
    list of float
        The finite absolute values, sorted.
    """
    if path in _VALUES:
        return _VALUES[path]
    out = []

    def walk(o):
        if isinstance(o, bool):
            return
        if isinstance(o, (int, float)):
            out.append(float(o))
        elif isinstance(o, str):
            out.extend(float(s) for s in re.findall(r"\d+(?:\.\d+)?(?:[eE][-+]?\d+)?", o))
        elif isinstance(o, dict):
            for k, v in o.items():
                walk(k)
                walk(v)
        elif isinstance(o, list):
            if len(o) > RAW_SERIES and all(isinstance(v, int | float) for v in o):
                return                            # a raw series: samples, not results
            for v in o:
                walk(v)

    with open(path) as f:
        walk(json.load(f))
    dash = _load_dashboard()
    if dash is not None:
        try:
            run = dash.load(path)
        except ValueError:
            run = None
        if run is not None:
            walk(run["ratios"])
    vals = sorted(abs(v) for v in out if math.isfinite(v))
    _VALUES[path] = vals
    return vals


def matches(num: str, unit: str, values) -> bool:
    """Whether a quoted number is one of the values at the precision shown.

    Parameters
    ----------
    num : str
        The number as written (``"16.9"``, ``"1.4e-8"``, ``"37"``).
    unit : str
        Its unit or ratio sign (see `quoted_numbers`).
    values : sequence of float
        Sorted absolute values of the named files.

    Returns
    -------
    bool
        True when some value, scaled for the unit, rounds to ``num``.
    """
    import bisect

    mantissa, _, exponent = num.lower().partition("e")
    decimals = len(mantissa.partition(".")[2])
    scale10 = 10.0 ** int(exponent) if exponent else 1.0
    shown = float(num)
    half = 0.5 * 10.0 ** (-decimals) * scale10 * (1 + 1e-9) + 1e-15 * shown
    for s in SCALES[unit]:
        lo, hi = (shown - half) / s, (shown + half) / s
        j = bisect.bisect_left(values, lo)
        if j < len(values) and values[j] <= hi:
            return True
    return False


def check_doc(path: Path, root: Path = ROOT) -> list[str]:
    """The quoted numbers of one document not found in the files it names.

    Parameters
    ----------
    path : Path
        A Markdown document.
    root : Path
        The folder results-file paths are relative to.

    Returns
    -------
    list of str
        One message per unbacked number (empty when every number is backed).
    """
    problems = []
    text = path.read_text()
    for heading, blocks, inherited in sections(text):
        current = None                            # the files named last in this section
        for lines, files in blocks:
            if files:
                current = files
            patterns = current if current else inherited
            quoted = [(lineno, num, unit) for lineno, line, in_unit in table_units(lines)
                      for num, unit in quoted_numbers(line, in_unit)]
            if not quoted:
                continue
            named = sorted({f for p in patterns for f in glob.glob(str(root / p))})
            for p in sorted(p for p in patterns if not glob.glob(str(root / p))):
                problems.append(f"{path.name}: section {heading!r} names {p}, which does not "
                                f"exist")
            values = sorted(v for f in named for v in file_values(f))
            for lineno, num, unit in quoted:
                if not named:
                    problems.append(f"{path.name}:{lineno}: {num}{unit} quoted in section "
                                    f"{heading!r}, which names no results file")
                elif not matches(num, unit, values):
                    problems.append(f"{path.name}:{lineno}: {num}{unit} is in none of "
                                    f"{[Path(f).name for f in named]}")
    return problems


# -- the check on the real docs --------------------------------------------------
@pytest.mark.parametrize("doc", DOCS, ids=[d.name for d in DOCS])
def test_every_quoted_number_is_in_a_named_results_file(doc):
    problems = check_doc(doc)
    assert not problems, "\n".join(problems)


# -- the check itself, on fixture docs -------------------------------------------
@pytest.fixture
def fixture_root(tmp_path):
    res = tmp_path / "benchmarks" / "results"
    res.mkdir(parents=True)
    (res / "run.json").write_text(json.dumps(
        {"speedup": 16.87, "err": {"affine": 0.0101, "frac": 0.00137},
         "note": "floor 1.4e-08", "step_s": 0.00176, "bodies": [25525]}))
    return tmp_path


def _doc(root, text):
    p = root / "doc.md"
    p.write_text(text)
    return p


def test_a_right_doc_passes(fixture_root):
    doc = _doc(fixture_root, "# Run\n\nFrom `benchmarks/results/run.json`: 16.9x per step "
                             "(K=512, B=1), error 0.0101, 0.137 % radii, 1.76 ms a step, "
                             "floor 1.4e-8, 25 525 bodies, at 1e6 for 100 steps.\n")
    assert check_doc(doc, fixture_root) == []


def test_a_wrong_number_fails(fixture_root):
    doc = _doc(fixture_root, "# Run\n\nFrom benchmarks/results/run.json: 17.9x per step.\n")
    problems = check_doc(doc, fixture_root)
    assert len(problems) == 1 and "17.9x" in problems[0] and "doc.md:3" in problems[0]


def test_rounding_is_the_precision_shown(fixture_root):
    values = file_values(str(fixture_root / "benchmarks" / "results" / "run.json"))
    assert matches("16.9", "x", values) and matches("17", "x", values)
    assert not matches("16.8", "x", values) and not matches("16.88", "x", values)
    assert matches("16.870", "x", values) and not matches("16.871", "x", values)
    assert matches("0.137", "%", values) and not matches("0.137", "", values)
    assert matches("1.76", "ms", values) and not matches("1.76", "", values)


def test_a_number_without_a_named_file_fails(fixture_root):
    doc = _doc(fixture_root, "# Run\n\nFrom benchmarks/results/run.json.\n\n"
                             "## Another\n\n16.9x, here too.\n\n# Elsewhere\n\n16.9x.\n")
    problems = check_doc(doc, fixture_root)
    # the subsection inherits its parent's file; the next top-level section does not
    assert len(problems) == 1
    assert "Elsewhere" in problems[0] and "names no results file" in problems[0]


def test_raw_series_do_not_back_a_number(fixture_root):
    res = fixture_root / "benchmarks" / "results"
    (res / "samples.json").write_text(json.dumps({"median": 0.5,
                                                  "samples": [0.01 * k for k in range(200)]}))
    doc = _doc(fixture_root, "# Run\n\nbenchmarks/results/samples.json: 0.5 and 0.37.\n")
    problems = check_doc(doc, fixture_root)
    assert len(problems) == 1 and "0.37" in problems[0]


def test_a_missing_file_fails(fixture_root):
    doc = _doc(fixture_root, "# Run\n\nbenchmarks/results/gone.json: 16.9x.\n")
    assert "does not exist" in check_doc(doc, fixture_root)[0]
    doc = _doc(fixture_root, "# Run\n\n`pytest --benchmark-json=benchmarks/results/gone.json`\n")
    assert check_doc(doc, fixture_root) == []


def test_what_is_not_a_measurement(fixture_root):
    line = ("Issue 15, 2026-12-18, commit 687f6ca, x86-64, fidelity_galaxy, K=512, B=0.5, "
            "dt = 0.01, `0.25 m`, [a](img/x1.5.png), at least 8x, <= 0.1x, at most 0.3x, "
            "100 steps at 1e6 stars, `10/50/90 %`, 1/60 s")
    assert quoted_numbers(line) == []
    assert quoted_numbers("0.74-0.78x, 37x, 28 %, 2e-9, 3.0e+07, 2.4 / 4.5 / 3.3 %") == [
        ("0.74", "x"), ("0.78", "x"), ("37", "x"), ("28", "%"), ("2e-9", ""),
        ("3.0e+07", ""), ("2.4", "%"), ("4.5", "%"), ("3.3", "%")]
    doc = _doc(fixture_root, "# Run\n\n```\n12.34x in a code block\n```\n\n## 9.99x heading\n")
    assert check_doc(doc, fixture_root) == []
