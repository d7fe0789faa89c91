"""The HTML pages: the list of policies and one policy (graph, theta plot, Table I)."""

from __future__ import annotations

from functools import cache
from html import escape
from importlib import resources
from string import Template

import numpy as np

from tendril.policy_file import PolicyFile

from .figures import state_graph, theta_plot
from .storage import Labels, PolicyMeta


@cache
def _asset(name: str) -> str:
    return resources.files("tendril.api").joinpath("web", name).read_text()


def page(title: str, body: str) -> str:
    return Template(_asset("page.html")).substitute(title=escape(title), style=_asset("style.css"), body=body)


def badges(labels: Labels) -> str:
    return "".join(f'<span class="badge alias">{escape(a)}</span>' for a in labels.aliases) + "".join(
        f'<span class="badge">{escape(t)}</span>' for t in labels.tags)


def not_found_page(what: str) -> str:
    """A 404 a person reads: what is missing, and the way back."""
    return page("Not found", f'<h1>Not found</h1><p class="empty">{escape(what)} is not stored here. '
                             '<a href="/">All policies</a></p>')


def policy_list(rows: list[tuple[PolicyMeta, Labels]], filters: dict[str, str] | None = None) -> str:
    filters = {k: v for k, v in (filters or {}).items() if v}
    if not rows and filters:
        wanted = ", ".join(f"{escape(k)} <code>{escape(v)}</code>" for k, v in filters.items())
        body = f'<h1>Policies</h1><p class="empty">No policy with {wanted}. <a href="/">All policies</a></p>'
        return page("Policies", body)
    if not rows:
        body = ('<h1>Policies</h1><p class="empty">No policy is stored yet. A learner uploads one with '
                '<code>POST /policies</code>.</p>')
        return page("Policies", body)
    lines = [f'<tr><td><a href="/ui/policies/{m.id}">{m.id}</a></td><td>{escape(m.scenario)}</td>'
             f'<td>{escape(m.robot)}</td><td>v{m.version}</td><td>{badges(labels)}</td>'
             f'<td class="mono">{escape(m.run_id)}</td><td>{escape(m.created_at[:19].replace("T", " "))}</td>'
             f'<td class="mono" title="{escape(m.checksum)}">{escape(m.checksum[7:19])}</td></tr>'
             for m, labels in rows]
    body = ('<h1>Policies</h1><p class="muted">Newest first. Each version is immutable; aliases move.</p>'
            '<div class="card"><table class="policies"><thead><tr><th>id</th><th>scenario</th><th>robot</th>'
            '<th>version</th><th>aliases · tags</th><th>run</th><th>created (UTC)</th><th>sha256</th></tr></thead>'
            f'<tbody>{"".join(lines)}</tbody></table></div>')
    return page("Policies", body)


def facts(meta: PolicyMeta, policy: PolicyFile) -> str:
    prov = policy.provenance
    items = [
        ("run", prov.run_id), ("robots", ", ".join(prov.robot)),
        ("iterations × executions", f"{prov.iterations} × {prov.executions}"), ("seed", str(prov.seed)),
        ("α, β, γ", f"{prov.alpha:g}, {prov.beta:g}, {prov.gamma:g}"), ("link profile", prov.link_profile),
        ("final θ", ", ".join(f"{v:.3f}" for v in policy.theta)),
        ("warm start from", prov.warm_start_from or "none"), ("package", prov.package_version),
        ("stored (UTC)", meta.created_at[:19].replace("T", " ")), ("checksum", meta.checksum),
    ]
    return '<dl class="facts">' + "".join(
        f'<div{" class=wide" if k == "checksum" else ""}><dt>{escape(k)}</dt><dd>{escape(v)}</dd></div>'
        for k, v in items) + "</dl>"


def action_table(policy: PolicyFile) -> str:
    """Table I: one row per action, one column per state, shaded by the probability."""
    table = policy.table
    head = "".join(f'<th class="state">{escape(s)}</th>' for s in table.states)
    rows = []
    for action, values in zip(table.actions, np.asarray(table.percent)):
        cells = "".join(f'<td class="p" style="background: rgba(12,74,140,{v / 100 * 0.55:.3f})">{v:.1f}</td>'
                        for v in values)
        rows.append(f"<tr><th>{escape(action)}</th>{cells}</tr>")
    return (f'<table class="table-i"><thead><tr><th>action</th>{head}</tr></thead>'
            f'<tbody>{"".join(rows)}</tbody></table>')


def camera_views(policy: PolicyFile) -> str:
    """The tip camera's view of each state, in the state graph's grid (Fig. 2's pictures)."""
    if not policy.thumbnails:
        return ""
    shape = policy.scenario.lattice().shape
    half = max(1, len(shape) // 2)
    columns = int(np.prod(shape[half:]))
    cells = []
    for name, s_obj in zip(policy.table.states, policy.memory.S_obj):
        image = policy.thumbnails.get(name)
        picture = (f'<img src="data:image/png;base64,{image}" alt="tip camera at {name}">' if image
                   else '<div class="no-view">not seen</div>')
        goal = " goal" if s_obj else ""
        caption = f"{name}" + (f" · S_obj {s_obj:.2f}" if s_obj else "")
        cells.append(f'<figure class="view{goal}">{picture}<figcaption>{caption}</figcaption></figure>')
    return (f'<h2>Tip-camera views</h2><p class="caption">What the robot showed the learner in each state, '
            f'in the same grid; states that see the goal are outlined.</p>'
            f'<div class="card"><div class="views" style="grid-template-columns: repeat({columns}, 1fr)">'
            f'{"".join(cells)}</div></div>')


def policy_page(meta: PolicyMeta, labels: Labels, policy: PolicyFile) -> str:
    n = len(policy.table.states)
    body = f"""
<p class="muted"><a href="/">← all policies</a></p>
<h1>Policy {meta.id} · {escape(meta.scenario)} · {escape(meta.robot)} · v{meta.version}</h1>
<div>{badges(labels)}</div>
{facts(meta, policy)}
<p class="links"><a href="/policies/{meta.id}/download">policy file (JSON)</a>
<a href="/policies/{meta.id}/table">table</a><a href="/policies/{meta.id}/theta">theta history</a></p>
<h2>State graph</h2>
<p class="caption">The {n} states of the lattice as in the paper's Fig. 2
(rows: the proximal DoFs, columns: the distal ones);
each arrow is a move, its width and colour the probability of taking it; the ring and the percentage inside a state
are the probability of staying.</p>
<div class="card">{state_graph(policy)}
<div class="legend-row"><span><span class="swatch goal"></span>goal in view (S_obj &gt; 0)</span>
<span><span class="swatch"></span>observed, no goal</span><span><span class="swatch unseen"></span>never observed</span>
<span><span class="swatch arrow"></span>move probability 0 → 100%</span></div></div>
{camera_views(policy)}
<h2>Convergence of θ</h2>
<p class="caption">The mean of θ over the executions at each iteration.</p>
<div class="card">{theta_plot(policy)}</div>
<h2>Action probabilities (Table I, %)</h2>
<div class="card">{action_table(policy)}</div>
"""
    return page(f"Policy {meta.id}", body)
