"""Result tables in the paper's layout: per category and overall, paper units.

MDE, CD and EMD in cm and MSE in 1e-2 m^2 (synthetic data), best value of a
column in bold and the second underlined. Only rows of one statistic kind are
ranked together (``benchmarks.stats.KIND``).
"""

from __future__ import annotations

from typing import Any

from benchmarks.stats import KIND

__all__ = ["UNITS", "markdown_table"]

#: metric -> (column label, factor from meters / m^2)
UNITS = {"mse": ("MSE [1e-2 m^2]", 100.0), "mde": ("MDE [cm]", 100.0),
         "chamfer": ("CD [cm]", 100.0), "emd": ("EMD [cm]", 100.0)}
GROUPS = ("deformable", "articulated", "rigid", "overall")


def markdown_table(results: list[dict[str, Any]], statistic: str = "mean") -> str:
    """One row per results file: each group's four metrics at ``statistic``."""
    if statistic not in KIND:
        raise ValueError(f"unknown statistic {statistic!r}; known: {', '.join(KIND)}")
    groups = [g for g in GROUPS if any(g in r["summary"][statistic]["mde"] for r in results)]
    cols = [(g, m) for g in groups for m in UNITS]
    values = []
    for r in results:
        row = []
        for g, m in cols:
            v = r["summary"][statistic][m].get(g)
            # ranked as printed (two decimals), so that equal printed values tie
            row.append(None if v is None else round(v * UNITS[m][1], 2))
        values.append(row)
    marks = [[""] * len(cols) for _ in results]
    for c in range(len(cols)):
        ranked = sorted({v[c] for v in values if v[c] is not None})
        for r, v in enumerate(values):
            if v[c] is not None and ranked and v[c] == ranked[0]:
                marks[r][c] = "best"
            elif v[c] is not None and len(ranked) > 1 and v[c] == ranked[1]:
                marks[r][c] = "second"
    head = ["entry"] + [f"{g} {UNITS[m][0]}" for g, m in cols]
    lines = ["| " + " | ".join(head) + " |", "|" + "|".join(" --- " for _ in head) + "|"]
    for r, res in enumerate(results):
        cells = [f"{res['model']}-{statistic}"]
        for c, v in enumerate(values[r]):
            text = "-" if v is None else f"{v:.2f}"
            if marks[r][c] == "best":
                text = f"**{text}**"
            elif marks[r][c] == "second":
                text = f"<u>{text}</u>"
            cells.append(text)
        lines.append("| " + " | ".join(cells) + " |")
    n = {res["num_scenes"] for res in results}
    return "\n".join(lines) + f"\n\n{statistic} ({KIND[statistic]}) over {sorted(n)} scenes."
