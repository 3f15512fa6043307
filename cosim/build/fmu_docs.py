"""The ``documentation/index.html`` every FMU carries (FMI 2.0 section 2.1, FMI 3.0 section 2.5):
its model readme (:func:`tdpa.build.readmes.documentation_html`: the equations, the variables
with units, the sampling requirement, for the native FMU the compiler flags) as one
self-contained HTML page; the container's from its model description.

The readmes use a small part of Markdown (headings, paragraphs, ``-`` lists, pipe tables, code
fences, inline code and links), and :func:`markdown_html` turns exactly that part into HTML;
everything else is escaped text, so the page always shows what the readme says.
"""
from __future__ import annotations

import html
import re

__all__ = ["DOC_ENTRY", "markdown_html", "container_documentation"]

DOC_ENTRY = "documentation/index.html"

_STYLE = ("body{font-family:sans-serif;max-width:60em;margin:2em auto;line-height:1.4}"
          "code,pre{font-family:monospace}pre{background:#f4f4f4;padding:.6em;overflow:auto}"
          "table{border-collapse:collapse}td,th{border:1px solid #bbb;padding:.2em .5em;text-align:left}")


def _inline(text: str) -> str:
    """Escaped ``text`` with `code` spans and [links](target)."""
    parts = re.split(r"(`[^`]*`)", text)
    out = []
    for part in parts:
        if part.startswith("`") and part.endswith("`") and len(part) >= 2:
            out.append(f"<code>{html.escape(part[1:-1])}</code>")
        else:
            escaped = html.escape(part.replace("\\|", "|"))
            out.append(re.sub(r"\[([^\]]+)\]\(([^)\s]+)\)", r'<a href="\2">\1</a>', escaped))
    return "".join(out)


def _cells(row: str) -> list[str]:
    cells = re.split(r"(?<!\\)\|", row.strip().strip("|"))
    return [c.strip() for c in cells]


def markdown_html(text: str, title: str) -> str:
    """A complete HTML 5 page titled ``title`` with the readme ``text``."""
    lines = text.splitlines()
    body = []
    i = 0
    while i < len(lines):
        line = lines[i]
        if line.startswith("```"):
            block = []
            i += 1
            while i < len(lines) and not lines[i].startswith("```"):
                block.append(lines[i])
                i += 1
            body.append("<pre>" + html.escape("\n".join(block)) + "</pre>")
            i += 1
        elif m := re.match(r"(#{1,6}) (.*)", line):
            level = len(m.group(1))
            body.append(f"<h{level}>{_inline(m.group(2))}</h{level}>")
            i += 1
        elif line.startswith("|"):
            rows = []
            while i < len(lines) and lines[i].startswith("|"):
                rows.append(_cells(lines[i]))
                i += 1
            header, rest = rows[0], [r for r in rows[1:] if not all(set(c) <= set("-:") for c in r)]
            body.append("<table><tr>" + "".join(f"<th>{_inline(c)}</th>" for c in header) + "</tr>"
                        + "".join("<tr>" + "".join(f"<td>{_inline(c)}</td>" for c in r) + "</tr>" for r in rest)
                        + "</table>")
        elif line.startswith("- "):
            items = []
            while i < len(lines) and (lines[i].startswith("- ") or lines[i].startswith("  ")):
                if lines[i].startswith("- "):
                    items.append(lines[i][2:])
                else:
                    items[-1] += " " + lines[i].strip()
                i += 1
            body.append("<ul>" + "".join(f"<li>{_inline(t)}</li>" for t in items) + "</ul>")
        elif not line.strip():
            i += 1
        else:
            para = []
            while i < len(lines) and lines[i].strip() and not re.match(r"(#{1,6} |```|\||- )", lines[i]):
                para.append(lines[i].strip())
                i += 1
            body.append(f"<p>{_inline(' '.join(para))}</p>")
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<title>{html.escape(title)}</title>\n<style>{_STYLE}</style>\n</head>\n<body>\n"
            + "\n".join(body) + "\n</body>\n</html>\n")


def container_documentation(md, *, step_size_s: float, connections) -> bytes:
    """``documentation/index.html`` of the container FMU with the fmpy ``ModelDescription`` ``md``:
    what it holds, its fixed internal step, its connections and its variables with units."""
    rows = ["| Variable | Causality | Type | Unit | Start | Description |", "|---|---|---|---|---|---|"]
    for v in md.modelVariables:
        if v.causality == "independent":
            continue
        cells = (f"`{v.name}`", v.causality, v.type, v.unit or "", v.start if v.start is not None else "",
                 (v.description or "").replace("|", "\\|"))
        rows.append("| " + " | ".join(str(c) for c in cells) + " |")
    text = "\n".join([
        f"# {md.modelName}", "", md.description or "", "",
        "## Equations", "",
        "The equations are those of the two FMUs it holds: `ExcaliburWall` (instance `plant`) and",
        "`PassivityController` (instance `controller`); each carries its own documentation/index.html",
        "under `resources/`. The connections:", "",
        *(f"- `{c}`" for c in connections), "",
        "## Sampling", "",
        f"Every communication step runs internal steps of exactly {step_size_s * 1e3:g} ms",
        "(`fixedInternalStepSize`), each stepping both FMUs with the inputs they hold, then copying",
        "every connection (a Jacobi master: one sample of delay on each connection). Pass the output",
        f"interval ({step_size_s:g} s) to the host; a longer one only thins the output.", "",
        "## Variables", "", *rows, ""])
    return markdown_html(text, f"{md.modelName}: model documentation").encode("utf-8")
