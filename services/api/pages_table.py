"""Table I (actions x states, percent) as HTML: a policy's own, beside the paper's, and several side by side."""

from __future__ import annotations

from html import escape

import numpy as np

from tendril.paper import mean_absolute_difference, paper_percent_for
from tendril.policy_file import PolicyFile

from .figures import SMALL_LATTICE, dof_symbol

MAX_TABLE_STATES = 200  # states a table shows; GET /policies/{id}/table has them all
STAY_NOTE = ("The lattice has a stay per section (a = 0 on its DoF), as the paper's Table I has: both leave the "
             "robot where it is, so the two rows are equal and the chance of staying is their sum.")


def action_labels(policy: PolicyFile) -> list[str]:
    """Each action's name, told apart where names repeat (the planar table's two 'stay'): by its section,
    and its DoF when that section has two."""
    lattice = policy.scenario.lattice()
    names = list(policy.table.actions)
    sections = [s.name for s in policy.scenario.robot.sections]
    labels = []
    for a, name in enumerate(names):
        if names.count(name) > 1:
            d, _ = lattice.action_dof(a)
            section = lattice.dofs[d].section
            shared = sum(1 for dof in lattice.dofs if dof.section == section) > 1
            name = f"{name} ({sections[section]}{' ' + dof_symbol(lattice, d) if shared else ''})"
        labels.append(name)
    return labels


def repeats(policy: PolicyFile) -> bool:
    return len(set(policy.table.actions)) < len(policy.table.actions)


def paper_percent(policy: PolicyFile) -> np.ndarray | None:
    """The paper's Table I, when this policy's table is the paper's planar one."""
    return paper_percent_for(policy.scenario.name, list(policy.table.actions), list(policy.table.states))


def cells(values) -> str:
    return "".join(f'<td class="p" style="background: rgba(12,74,140,{min(max(v, 0.0), 100.0) / 100 * 0.55:.3f})">'
                   f'{v:.1f}</td>' for v in values)


def difference_cells(values) -> str:
    """Signed: blue where ours is higher, orange where lower, stronger as the difference grows."""
    out = []
    for v in values:
        rgb = "12,74,140" if v > 0 else "217,119,6"
        out.append(f'<td class="p d" style="background: rgba({rgb},{min(abs(v) / 40, 1.0) * 0.5:.3f})">'
                   f'{"+" if v > 0.05 else "−" if v < -0.05 else ""}{abs(v):.1f}</td>')
    return "".join(out)


def state_head(states: list[str], first: str = "<th>action</th>") -> str:
    return f'<thead><tr>{first}{"".join(f"<th class=state>{escape(s)}</th>" for s in states)}</tr></thead>'


def action_table(policy: PolicyFile, states: np.ndarray | None = None) -> str:
    """Table I: one row per action, one column per state (of ``states`` only, when given), shaded by the
    probability; beside the paper's, with the difference, for the paper's planar scenario."""
    paper = paper_percent(policy)
    if paper is not None:
        return table_with_paper(policy, paper)
    columns = np.arange(len(policy.table.states)) if states is None else np.sort(np.asarray(states))
    rows = "".join(f"<tr><th>{escape(label)}</th>{cells(values[columns[:MAX_TABLE_STATES]])}</tr>"
                   for label, values in zip(action_labels(policy), np.asarray(policy.table.percent)))
    note = f'<p class="caption">{STAY_NOTE}</p>' if repeats(policy) else ""
    names = [policy.table.states[int(s)] for s in columns[:MAX_TABLE_STATES]]
    return (f'<table class="table-i">{state_head(names)}<tbody>{rows}</tbody></table>'
            f'{cut_note(len(columns))}{note}')


def cut_note(n: int) -> str:
    """What a table leaves out of ``n`` states, if anything."""
    if n <= MAX_TABLE_STATES:
        return ""
    return f'<p class="caption">The first {MAX_TABLE_STATES} of {n} states; the policy\'s table in JSON has every one.</p>'


def table_with_paper(policy: PolicyFile, paper: np.ndarray) -> str:
    ours = np.asarray(policy.table.percent, dtype=float)
    difference = ours - paper
    labels = action_labels(policy)
    groups = "".join(
        f'<tbody class="action"><tr><th rowspan="3" scope="rowgroup">{escape(label)}</th><td class="who">ours</td>'
        f'{cells(o)}</tr><tr class="paper"><td class="who">paper</td>{cells(p)}</tr>'
        f'<tr class="diff"><td class="who">difference</td>{difference_cells(d)}</tr></tbody>'
        for label, o, p, d in zip(labels, ours, paper, difference))
    a, s = np.unravel_index(int(np.argmax(np.abs(difference))), difference.shape)
    mad = mean_absolute_difference(ours, paper)
    return (f'<table class="table-i with-paper">{state_head(policy.table.states, "<th>action</th><th></th>")}'
            f'{groups}</table>'
            f'<p class="mad">Mean absolute difference from the paper: <strong data-mad="{mad:.4f}">{mad:.2f}</strong> '
            f'percentage points over {difference.size} cells; the largest is {difference[a, s]:+.1f} '
            f'({escape(labels[a])} in {escape(policy.table.states[s])}).</p><p class="caption">{STAY_NOTE}</p>')


def comparison_table(ids: list[int], policies: list[PolicyFile]) -> str:
    """Several policies' Table I in one table: for a small lattice, a row per policy under each action (and
    the paper's, for its planar scenario); for a big one, each policy's most likely action in each state."""
    first = policies[0]
    if any(p.table.actions != first.table.actions or p.table.states != first.table.states for p in policies):
        return ('<p class="empty">These policies have different lattices (states or actions), so their Table I '
                'cannot be set side by side; each policy\'s page has its own.</p>')
    if len(first.table.states) > SMALL_LATTICE:
        return most_likely_table(ids, policies)
    paper = paper_percent(first) if all(paper_percent(p) is not None for p in policies) else None
    who = [f"policy {i}" for i in ids] + (["paper"] if paper is not None else [])
    groups = []
    for a, label in enumerate(action_labels(first)):
        rows = [np.asarray(p.table.percent, dtype=float)[a] for p in policies] + ([paper[a]] if paper is not None else [])
        body = "".join(f'<tr{" class=paper" if name == "paper" else ""}>'
                       f'{f"<th rowspan={len(rows)} scope=rowgroup>{escape(label)}</th>" if k == 0 else ""}'
                       f'<td class="who">{name}</td>{cells(values)}</tr>' for k, (name, values) in enumerate(zip(who, rows)))
        groups.append(f'<tbody class="action">{body}</tbody>')
    note = f'<p class="caption">{STAY_NOTE}</p>' if repeats(first) else ""
    return (f'<table class="table-i compare">{state_head(first.table.states, "<th>action</th><th></th>")}'
            f'{"".join(groups)}</table>{note}')


def most_likely_table(ids: list[int], policies: list[PolicyFile]) -> str:
    labels = action_labels(policies[0])
    tables = [np.asarray(p.table.percent, dtype=float) for p in policies]
    head = "".join(f"<th>policy {i}</th>" for i in ids)
    rows = []
    for s, state in enumerate(policies[0].table.states[:MAX_TABLE_STATES]):
        best = [int(np.argmax(t[:, s])) for t in tables]
        agree = " agree" if len(set(best)) == 1 else ""
        row = "".join(f'<td>{escape(labels[b])} <span class="muted">{t[b, s]:.0f}%</span></td>'
                      for b, t in zip(best, tables))
        rows.append(f'<tr class="state-row{agree}"><th>{escape(state)}</th>{row}</tr>')
    return (f'<p class="caption">The lattice has {len(policies[0].table.states)} states: each policy\'s most likely '
            'action in each state, and its probability; rows where all agree are shaded.</p>'
            f'<table class="most-likely"><thead><tr><th>state</th>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table>'
            f'{cut_note(len(policies[0].table.states))}')


def distance_matrix(ids: list[int], policies: list[PolicyFile]) -> str:
    """The mean absolute difference between every two policies' tables (and from the paper's, when it applies)."""
    first = policies[0]
    if any(p.table.actions != first.table.actions or p.table.states != first.table.states for p in policies):
        return ""
    tables = [np.asarray(p.table.percent, dtype=float) for p in policies]
    papers = [paper_percent(p) for p in policies]
    paper_col = all(p is not None for p in papers)
    head = "".join(f"<th>policy {i}</th>" for i in ids) + ("<th>paper</th>" if paper_col else "")
    rows = []
    for i, t in zip(ids, tables):
        row = "".join(f'<td class="p">{mean_absolute_difference(t, u):.2f}</td>' for u in tables)
        if paper_col:
            row += f'<td class="p">{mean_absolute_difference(t, papers[0]):.2f}</td>'
        rows.append(f"<tr><th>policy {i}</th>{row}</tr>")
    return ('<h2>Distance between the tables</h2><p class="caption">Mean absolute difference of Table I, in '
            'percentage points.</p><div class="card"><table class="distances">'
            f'<thead><tr><th></th>{head}</tr></thead><tbody>{"".join(rows)}</tbody></table></div>')
