"""Two or more policies on one page: their facts, theta curves overlaid, Table I side by side."""

from __future__ import annotations

from html import escape

from tendril.paper import mean_absolute_difference
from tendril.policy_file import PolicyFile

from .figures_theta import SERIES_COLOURS, policy_series, theta_comparison
from .pages import MAX_COMPARE, page, when
from .pages_table import comparison_table, distance_matrix, paper_percent
from .storage import PolicyMeta


def parse_ids(values: list[str], max_id: int) -> list[int]:
    """Policy ids from ?ids=1,2,3 or ?ids=1&ids=2 (a form's ticks), in order, each once.

    ValueError, in words a person reads, for anything else: not numbers, out of range, fewer than two
    or more than MAX_COMPARE.
    """
    ids: list[int] = []
    for part in ",".join(values).split(","):
        part = part.strip()
        if not part:
            continue
        if not part.isdigit() or not 1 <= int(part) <= max_id:
            raise ValueError(f"{part[:40]!r} is not a policy id (a number from 1).")
        if int(part) not in ids:
            ids.append(int(part))
        if len(ids) > MAX_COMPARE:
            raise ValueError(f"At most {MAX_COMPARE} policies can be compared at once.")
    if len(ids) < 2:
        raise ValueError(f"Comparing needs 2 to {MAX_COMPARE} different policy ids, like /ui/compare?ids=1,2; "
                         "tick them in the list.")
    return ids


def summary_rows(metas: list[PolicyMeta], policies: list[PolicyFile]) -> str:
    rows = []
    for j, (meta, policy) in enumerate(zip(metas, policies)):
        prov = policy.provenance
        paper = paper_percent(policy)
        distance = "" if paper is None else f"{mean_absolute_difference(policy.table.percent, paper):.2f}"
        rows.append(f'<tr><td><span class="line-key" style="background: {SERIES_COLOURS[j % len(SERIES_COLOURS)]}">'
                    f'</span><a href="/ui/policies/{meta.id}">policy {meta.id}</a> · v{meta.version}</td>'
                    f'<td class="wrap">{escape(meta.scenario)}</td>'
                    f'<td class="wrap robots">{escape(meta.robot.replace(",", ", "))}</td>'
                    f'<td>{prov.iterations} × {prov.executions}</td><td>{prov.seed}</td>'
                    f'<td>{", ".join(f"{v:.3f}" for v in policy.theta)}</td><td class="p">{distance}</td>'
                    f'<td title="stored {when(meta.created_at)} UTC" class="mono clip">{escape(prov.run_id)}</td></tr>')
    return ('<div class="card"><table class="compared"><thead><tr><th>policy</th><th>scenario</th><th>robot</th>'
            '<th>iterations × executions</th><th>seed</th><th>final θ</th><th>from the paper</th><th>run</th>'
            f'</tr></thead><tbody>{"".join(rows)}</tbody></table></div>')


def compare_page(metas: list[PolicyMeta], policies: list[PolicyFile]) -> str:
    ids = [m.id for m in metas]
    series = [policy_series(f"policy {m.id}", p) for m, p in zip(metas, policies)]
    body = f"""
<p class="muted"><a href="/">← all policies</a></p>
<h1>Comparing policies {", ".join(str(i) for i in ids)}</h1>
<p class="caption">"From the paper" is the mean absolute difference of a policy's Table I from the paper's, in
percentage points, for the paper's planar scenario.</p>
{summary_rows(metas, policies)}
<h2>Convergence of θ</h2>
<p class="caption">The mean of θ over each policy's executions, a panel per component, a colour per policy.</p>
<div class="card">{theta_comparison(series)}</div>
<h2>Action probabilities (Table I, %)</h2>
<div class="card">{comparison_table(ids, policies)}</div>
{distance_matrix(ids, policies)}
"""
    return page("Compare " + ", ".join(str(i) for i in ids), body)
