"""The report as a typeset PDF: Typst (the ``typst`` package, its compiler and fonts in one wheel) from the
report's contents, the plots as SVG beside the source in a temporary folder.

Everything the student or the server wrote goes into the source as a Typst string literal (``#"..."``), so
no name, title or discussion can be read as markup. A report of the whole lab typesets in about 0.1 s
(matplotlib's figures take longer than Typst: see ``benchmarks/README.md``).
"""

from __future__ import annotations

import re
import tempfile
from pathlib import Path
from typing import Any

from gantry_core.report import Table, pole_text

from .report import Contents, footer, poly_text, run_line


def lit(text: str) -> str:
    """A Typst string literal (``#"..."``): only the backslash, the quote and line ends need escaping."""
    return '#"' + text.replace("\\", "\\\\").replace('"', '\\"').replace("\n", "\\n").replace("\r", "") + '"'


def label(text: str) -> str:
    """A label as content: its ``_x`` subscripts (ω_p, τ_s, x_c) as ``#sub``, the rest as string literals."""
    out, pos = [], 0
    for m in re.finditer(r"_([0-9A-Za-zα-ω]+)", text):
        if m.start() > pos:
            out.append(lit(text[pos:m.start()]))
        out.append(f"#sub({lit(m.group(1))[1:]})")
        pos = m.end()
    if pos < len(text):
        out.append(lit(text[pos:]))
    return "".join(out) or lit("")


def _table(t: Table) -> str:
    cols = len(t.columns)
    head = ", ".join(f"[*{label(c)}*]" for c in t.columns)
    cells = [f"[{label(c)}]" for row in t.rows for c in row.cells()]
    if not t.rows:
        cells = [f"table.cell(colspan: {cols})[{lit('no runs of this part kept')}]"]
    align = "(" + ", ".join(["left"] + ["right"] * (cols - 2) + ["left"]) + ")" if cols > 2 else "left"
    note = f"\n#text(size: 8pt)[{label(t.note)}]\n" if t.note else ""
    return (f"#block(breakable: false)[*{lit('Table ' + t.number)}:* {label(t.title)}\n"
            f"#table(columns: {cols}, align: {align}, stroke: 0.4pt + gray, inset: 4pt,\n"
            f"  table.header({head}),\n  {', '.join(cells)})\n]{note}\n")


def _matrix(rows: list[list[float]]) -> str:
    return "mat(" + "; ".join(", ".join(f"{v:.4f}" for v in r) for r in rows) + ")"


def source(c: Contents) -> str:
    m = c.model
    eig = ", ".join(pole_text(z) for z in m["eigenvalues"])
    authors = ", ".join(c.authors) or "no authors named"
    names = "".join(lit(a)[1:] + ", " for a in c.authors)
    s = [f"#set document(title: {lit(c.title)[1:]}, author: ({names}))",
         '#set page(paper: "a4", margin: (x: 2cm, y: 2cm), numbering: "1")',
         "#set text(size: 10pt, lang: \"en\")",
         "#set heading(numbering: none)",
         "#show heading.where(level: 1): set text(size: 13pt)",
         f"#align(center)[#text(size: 17pt, weight: \"bold\")[{lit(c.title)}] \\\n"
         f"  #text(size: 12pt)[{lit(authors)}] \\\n"
         f"  {lit((c.section + ' · ' if c.section else '') + c.date)}]",
         "= The model",
         f"State {label('x = [x_c, α, ẋ_c, α̇]')}, {lit('ẋ = A x + B v (eq. 6):')}",
         f"$ A = {_matrix(m['A'])} quad B = {_matrix([[b] for b in m['B']])} $",
         f"$ G_alpha (s) = (alpha(s))/(V(s)) = ({poly_text(m['G_num'])})/({poly_text(m['G_den'])}) $",
         f"{lit('Eigenvalues of A (eq. 13): ' + eig)}", ""]
    for part in c.parts:
        s.append(f"= {lit(part.title)}")
        s += [_table(t) for t in part.tables]
        for i, f in enumerate(part.figures):
            s.append(f"#figure(image(\"fig-{part.key}-{i}.svg\", width: 100%), caption: [{label(f.caption)}])")
        s.append(f"== {lit('Discussion')}")
        paras = [p.strip() for p in re.split(r"\n\s*\n", part.discussion) if p.strip()]
        s += [lit(p) + "\n" for p in paras] or [f"#text(fill: gray)[{lit('(none written)')}]"]
        s.append("")
    if c.appendix:
        s.append(f"= {lit('Appendix: failed and interrupted runs')}")
        for r in c.appendix:
            reason = f": {r['reason']}" if r.get("reason") else ""
            s.append(f"- {label(run_line(r))}: *{lit(r['state'])}*{lit(reason)}")
    s.append(f"\n#v(1em)\n#text(size: 8pt, fill: gray)[{lit(footer(c))}]")
    return "\n".join(s) + "\n"


def pdf(c: Contents) -> bytes:
    """The PDF, the figures' SVG beside the source (Typst typesets their text with its own fonts)."""
    import typst

    with tempfile.TemporaryDirectory(prefix="gantry-report-") as where:
        root = Path(where)
        for part in c.parts:
            for i, f in enumerate(part.figures):
                (root / f"fig-{part.key}-{i}.svg").write_text(f.svg)
        (root / "report.typ").write_text(source(c))
        out: Any = typst.compile(str(root / "report.typ"), root=str(root), ignore_system_fonts=True)
    return bytes(out)

