"""One policy's page: its provenance, state graph (Fig. 2), camera views, theta plot, Table I, and a form
that edits its tags and aliases through the REST API."""

from __future__ import annotations

from html import escape

import numpy as np

from tendril.policy_file import PolicyFile

from .figures import Slicing, default_slice, state_graph
from .figures_theta import theta_plot
from .pages import badges, page, path_part, script, when
from .pages_table import MAX_TABLE_STATES, action_table
from .schemas import RESERVED_ALIASES  # kept by the registry: no button removes them
from .storage import Labels, PolicyMeta

MAX_SLICE_TABS = 60  # links to other slices on one page; a lattice with more gets a window around this one
DOF_NAMES = {"kappa": "bending angle κ", "phi": "bending plane φ"}


def facts(meta: PolicyMeta, policy: PolicyFile, run_known: bool) -> str:
    prov = policy.provenance
    items = [
        ("run", escape(prov.run_id) if not run_known else
         f'<a href="/ui/runs/{path_part(prov.run_id)}">{escape(prov.run_id)}</a>'),
        ("robots", escape(", ".join(prov.robot))),
        ("iterations × executions", f"{prov.iterations} × {prov.executions}"), ("seed", str(prov.seed)),
        ("α, β, γ", f"{prov.alpha:g}, {prov.beta:g}, {prov.gamma:g}"), ("link profile", escape(prov.link_profile)),
        ("final θ", ", ".join(f"{v:.3f}" for v in policy.theta)),
        ("warm start from", escape(prov.warm_start_from or "none")), ("package", escape(prov.package_version)),
        ("stored (UTC)", when(meta.created_at)), ("checksum", escape(meta.checksum)),
    ]
    return '<dl class="facts">' + "".join(
        f'<div{" class=wide" if k == "checksum" else ""}><dt>{escape(k)}</dt><dd>{v}</dd></div>'
        for k, v in items) + "</dl>"


def chosen_slice(policy: PolicyFile, slicing: Slicing | None, asked: int | None) -> int | None:
    """The slice to draw: the one asked for when it exists, else the default; None for an unsliced lattice."""
    if slicing is None:
        return None
    return asked if asked is not None and 0 <= asked < slicing.count else default_slice(policy, slicing)


def slice_tabs(meta: PolicyMeta, policy: PolicyFile, slicing: Slicing, current: int) -> str:
    """Links to the graph's slices, those with a goal-viewing state marked: a window of them around this one."""
    sections = [s.name for s in policy.scenario.robot.sections]
    goals = {slicing.slice_of(s) for s, v in enumerate(policy.memory.S_obj) if v}
    low = max(0, min(current - MAX_SLICE_TABS // 2, slicing.count - MAX_SLICE_TABS))
    tabs = []
    for k in range(low, min(slicing.count, low + MAX_SLICE_TABS)):
        kind = " current" if k == current else ""
        kind += " has-goal" if k in goals else ""
        tabs.append(f'<a class="slice-tab{kind}" href="/ui/policies/{meta.id}?slice={k}#graph"'
                    f'{" aria-current=page" if k == current else ""}>{escape(slicing.label(k, sections))}</a>')
    dofs = slicing.lattice.dofs
    held = sorted({sections[dofs[d].section] for d in slicing.fixed}, key=sections.index)
    free = [DOF_NAMES[dofs[d].kind] for d in slicing.free]
    drawn = f"rows: its {free[0]}, columns: its {free[1]}" if len(free) == 2 else f"a row of its {free[0]}"
    # all slices at once: a grid like the lattice's own, the last held DoF along a row
    grid = (f' style="grid-template-columns: repeat({slicing.lattice.shape[slicing.fixed[-1]]}, max-content)"'
            if slicing.count <= MAX_SLICE_TABS else "")
    return (f'<p class="caption">{slicing.count} slices: each holds the {escape(" and ".join(held))} section at one '
            f'configuration and shows every configuration of the {escape(sections[-1])} section ({drawn}). A move to '
            f'another slice is counted in its state\'s "slices" percentage. Slices with a goal-viewing state are '
            f'outlined in gold.</p><nav class="slice-tabs" aria-label="slices"{grid}>{"".join(tabs)}</nav>')


def camera_views(policy: PolicyFile, states: np.ndarray, columns: int) -> str:
    """The tip camera's view of each state, in the state graph's grid (Fig. 2's pictures)."""
    if not policy.thumbnails:
        return ""
    cells = []
    for s in map(int, states[:MAX_TABLE_STATES]):
        name, s_obj = policy.table.states[s], policy.memory.S_obj[s]
        image = policy.thumbnails.get(name)
        picture = (f'<img src="data:image/png;base64,{escape(image)}" alt="tip camera at {escape(name)}">' if image
                   else '<div class="no-view">not seen</div>')
        goal = " goal" if s_obj else ""
        caption = escape(name) + (f" · S_obj {s_obj:.2f}" if s_obj else "")
        cells.append(f'<figure class="view{goal}">{picture}<figcaption>{caption}</figcaption></figure>')
    return (f'<h2>Tip-camera views</h2><p class="caption">What the robot showed the learner in each state, '
            f'in the same grid; states that see the goal are outlined.</p>'
            f'<div class="card"><div class="views" style="grid-template-columns: repeat({columns}, 1fr)">'
            f'{"".join(cells)}</div></div>')


def label_editor(meta: PolicyMeta, labels: Labels) -> str:
    """Tags and aliases, each with a remove button, and forms to add them; web/labels_edit.html sends them."""
    # DELETE /policies/{id}/tags/{tag} takes one path segment: a tag with a '/' cannot be removed there
    tags = "".join(f'<span class="chip">{escape(t)}<button type="button" class="remove" data-remove-tag="{escape(t)}" '
                   f'aria-label="remove tag {escape(t)}">×</button></span>' if "/" not in t else
                   f'<span class="chip" title="a tag with a / cannot be removed over REST">{escape(t)}</span>'
                   for t in labels.tags)
    aliases = "".join(
        f'<span class="chip alias">{escape(a)}' + ("" if a in RESERVED_ALIASES else
        f'<button type="button" class="remove" data-remove-alias="{escape(a)}" aria-label="remove alias {escape(a)}">×'
        '</button>') + "</span>" for a in labels.aliases)
    # The token field is in no form: nothing submits it, so it can never end up in a URL.
    return f"""
<h2>Tags and aliases</h2>
<div class="card editor" id="edit-labels" data-policy="{meta.id}" data-scenario="{escape(meta.scenario)}">
<div class="chips"><span class="muted">aliases</span> {aliases or '<span class="muted">none</span>'}</div>
<div class="chips"><span class="muted">tags</span> {tags or '<span class="muted">none</span>'}</div>
<div class="forms">
<form class="add-tags" method="post"><label>add tags <input name="tags" placeholder="paper, seed-0" required
 maxlength="1000"></label><button type="submit">Add</button></form>
<form class="set-alias" method="post"><label>point alias <input name="alias" placeholder="production" required
 maxlength="64"></label><button type="submit">here</button></form>
<label class="token">write token <input type="password" name="token" autocomplete="off"
 placeholder="kept in this tab only"></label>
</div>
<p class="edit-error" role="alert"></p>
</div>"""


def policy_page(meta: PolicyMeta, labels: Labels, policy: PolicyFile, run_known: bool = False,
                asked_slice: int | None = None) -> str:
    lattice = policy.scenario.lattice()
    slicing = Slicing.of(lattice)
    current = chosen_slice(policy, slicing, asked_slice)
    if slicing is None:
        n, tabs, states, table_note = len(policy.table.states), "", np.arange(lattice.n_states), ""
        columns = int(np.prod(lattice.shape[max(1, len(lattice.shape) // 2):]))
        graph_caption = (f"The {n} states of the lattice as in the paper's Fig. 2 (rows: the proximal DoFs, "
                         "columns: the distal ones)")
    else:
        tabs, states, columns = slice_tabs(meta, policy, slicing, current), slicing.states(current), slicing.shape[-1]
        table_note = (f'<p class="caption">The states of this slice; <a href="/policies/{meta.id}/table">the whole '
                      'table</a> is JSON.</p>')
        graph_caption = (f"Slice {current + 1} of {slicing.count} of the {lattice.n_states} states "
                         f"({escape(slicing.label(current, [s.name for s in policy.scenario.robot.sections]))})")
    body = f"""
<p class="muted"><a href="/">← all policies</a> · <a href="/ui/runs">runs</a></p>
<h1>Policy {meta.id} · {escape(meta.scenario)} · {escape(meta.robot)} · v{meta.version}</h1>
<div>{badges(labels)}</div>
{facts(meta, policy, run_known)}
<p class="links"><a href="/policies/{meta.id}/download">policy file (JSON)</a>
<a href="/policies/{meta.id}/table">table</a><a href="/policies/{meta.id}/theta">theta history</a></p>
<h2 id="graph">State graph</h2>
<p class="caption">{graph_caption};
each arrow is a move, its width and colour the probability of taking it; the ring and the percentage inside a state
are the probability of staying.</p>
{tabs}
<div class="card">{state_graph(policy, current)}
<div class="legend-row"><span><span class="swatch goal"></span>goal in view (S_obj &gt; 0)</span>
<span><span class="swatch"></span>observed, no goal</span><span><span class="swatch unseen"></span>never observed</span>
<span><span class="swatch arrow"></span>move probability 0 → 100%</span></div></div>
{camera_views(policy, states, columns)}
<h2>Convergence of θ</h2>
<p class="caption">The mean of θ over the executions at each iteration.</p>
<div class="card">{theta_plot(policy)}</div>
<h2>Action probabilities (Table I, %)</h2>
{table_note}
<div class="card">{action_table(policy, None if slicing is None else states)}</div>
{label_editor(meta, labels)}
"""
    return page(f"Policy {meta.id}", body, script("labels_edit.html"))
