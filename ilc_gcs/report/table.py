"""Table 5-1 style text and markdown tables of per-iteration maxima, and ours-vs-thesis tables."""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Mapping, Sequence

from protocol.summary import IterationSummary, TableRow

#: (IterationSummary attribute, column title) in Table 5-1's order.
TABLE_COLUMNS: tuple[tuple[str, str], ...] = (
    ("e_x_m", "|e_x| (m)"),
    ("e_y_m", "|e_y| (m)"),
    ("e_z_m", "|e_z| (m)"),
    ("phi_deg", "|phi| (deg)"),
    ("theta_deg", "|theta| (deg)"),
    ("psi_deg", "|psi| (deg)"),
)
FIELDS = tuple(f for f, _ in TABLE_COLUMNS)


@dataclass(frozen=True)
class ReferenceRow(TableRow):
    """A published row (e.g. of Table 5-1): iteration k and the six maxima."""

    @classmethod
    def from_values(cls, k: int, values: Sequence[float]) -> "ReferenceRow":
        if len(values) != len(FIELDS):
            raise ValueError(f"a reference row needs {len(FIELDS)} values {FIELDS}, got {len(values)}")
        return cls(k, *(float(v) for v in values))


def _num(value: float) -> str:
    return f"{value:.4e}" if math.isfinite(value) else ("nan" if math.isnan(value) else f"{value}")


def _ratio(ours: float, ref: float) -> str:
    if ref == 0 or not (math.isfinite(ours) and math.isfinite(ref)):
        return "-"
    return f"{ours / ref:.3f}"


def _text_grid(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    widths = [max(len(str(r[i])) for r in [header, *rows]) for i in range(len(header))]
    def line(cells: Sequence[str]) -> str:
        return "  ".join(str(c).rjust(w) for c, w in zip(cells, widths, strict=True)).rstrip()
    rule = "  ".join("-" * w for w in widths)
    return "\n".join([line(header), rule, *(line(r) for r in rows)])


def _md_cell(text: str) -> str:
    return text.replace("|", "\\|")


def _md_grid(header: Sequence[str], rows: Sequence[Sequence[str]]) -> str:
    header = [_md_cell(h) for h in header]
    out = ["| " + " | ".join(header) + " |", "|" + "|".join(["---:"] * len(header)) + "|"]
    out += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(out)


def _summary_rows(summaries: Sequence[IterationSummary]) -> list[list[str]]:
    rows = []
    for s in summaries:
        row = [str(s.k), *(_num(getattr(s, f)) for f in FIELDS)]
        if s.aborted:
            row[0] += "*"
        rows.append(row)
    return rows


def _footnote(summaries: Sequence[IterationSummary]) -> str:
    notes = [f"* k = {s.k} aborted: {s.note}" for s in summaries if s.aborted]
    return ("\n" + "\n".join(notes)) if notes else ""


def format_table(summaries: Sequence[IterationSummary], title: str = "") -> str:
    """Plain-text Table 5-1: k and the six maxima in %.4e; aborted iterations are starred."""
    header = ["k", *(t for _, t in TABLE_COLUMNS)]
    body = _text_grid(header, _summary_rows(summaries)) + _footnote(summaries)
    return f"{title}\n{body}" if title else body


def format_markdown(summaries: Sequence[IterationSummary], title: str = "") -> str:
    """The same table as GitHub markdown."""
    header = ["k", *(t for _, t in TABLE_COLUMNS)]
    body = _md_grid(header, _summary_rows(summaries)) + _footnote(summaries)
    return f"**{title}**\n\n{body}" if title else body


def _comparison_rows(
    ours: Sequence[IterationSummary], reference: Sequence[ReferenceRow] | Mapping[int, ReferenceRow]
) -> list[list[str]]:
    by_k = dict(reference) if isinstance(reference, Mapping) else {r.k: r for r in reference}
    rows: list[list[str]] = []
    for s in ours:
        if s.k not in by_k:
            continue
        ref = by_k[s.k]
        rows.append([str(s.k), "ours", *(_num(getattr(s, f)) for f in FIELDS)])
        rows.append(["", "thesis", *(_num(getattr(ref, f)) for f in FIELDS)])
        rows.append(["", "ratio", *(_ratio(getattr(s, f), getattr(ref, f)) for f in FIELDS)])
    return rows


def format_comparison(
    ours: Sequence[IterationSummary],
    reference: Sequence[ReferenceRow] | Mapping[int, ReferenceRow],
    title: str = "",
    markdown: bool = False,
) -> str:
    """Ours, the reference and ours/reference for every k present in both."""
    header = ["k", "", *(t for _, t in TABLE_COLUMNS)]
    rows = _comparison_rows(ours, reference)
    if markdown:
        body = _md_grid(header, rows)
        return f"**{title}**\n\n{body}" if title else body
    body = _text_grid(header, rows)
    return f"{title}\n{body}" if title else body


def ratios(
    ours: Sequence[IterationSummary], reference: Sequence[ReferenceRow] | Mapping[int, ReferenceRow]
) -> dict[int, dict[str, float]]:
    """ours / reference per k and column (nan where the reference is 0), for acceptance checks."""
    by_k = dict(reference) if isinstance(reference, Mapping) else {r.k: r for r in reference}
    out: dict[int, dict[str, float]] = {}
    for s in ours:
        if s.k in by_k:
            ref = by_k[s.k]
            out[s.k] = {
                f: (getattr(s, f) / getattr(ref, f) if getattr(ref, f) != 0 else math.nan) for f in FIELDS
            }
    return out
