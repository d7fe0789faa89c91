"""The runs' pages: every run with its status and progress, and one run, live while it trains."""

from __future__ import annotations

from html import escape

from .figures_theta import theta_figure
from .pages import page, path_part, script, when
from .storage import StoredRun
from .storage.runs import ACTIVE

STATUSES = ("queued", "running", "succeeded", "failed", "cancelled")
RUN_X_LABEL = "iterations done, over all executions"
SHORT_ID = 12  # characters of a run id in the list; the whole id is its link's title and on its page


def status_badge(status: str) -> str:
    return f'<span class="status {escape(status)}">{escape(status)}</span>'


def progress_bar(run: StoredRun) -> str:
    share = run.iteration / run.total if run.total else 0.0
    return (f'<div class="progress" role="progressbar" aria-valuemin="0" aria-valuemax="{run.total}" '
            f'aria-valuenow="{run.iteration}"><div class="progress-fill" style="width: {100 * share:.1f}%"></div></div>'
            f'<span class="progress-text">{run.iteration} / {run.total} ({100 * share:.0f}%)</span>')


def short(text: str, limit: int) -> str:
    return escape(text if len(text) <= limit else text[:limit] + "…")


def run_link(run_id: str) -> str:
    return f'<a class="mono" href="/ui/runs/{path_part(run_id)}" title="{escape(run_id)}">{short(run_id, SHORT_ID)}</a>'


def status_filter(current: str | None) -> str:
    links = ['<a href="/ui/runs"' + (' aria-current="page"' if current is None else "") + ">all</a>"]
    links += [f'<a href="/ui/runs?status={s}"' + (' aria-current="page"' if s == current else "") + f">{s}</a>"
              for s in STATUSES]
    return f'<nav class="filters" aria-label="status">{"".join(links)}</nav>'


def run_list(runs: list[StoredRun], status: str | None = None) -> str:
    head = f"<h1>Runs</h1>{status_filter(status)}"
    if not runs:
        empty = (f"No run is {escape(status)}. <a href=\"/ui/runs\">All runs</a>" if status else
                 "No run has been started yet. <code>POST /runs</code> starts one; <code>tendril up</code> does.")
        return page("Runs", f'{head}<p class="empty">{empty}</p>')
    lines = []
    for run in runs:
        spec = run.request
        policy = f'<a href="/ui/policies/{run.policy_id}">policy {run.policy_id}</a>' if run.policy_id else ""
        error = f'<div class="error-line" title="{escape(run.error)}">{short(run.error, 60)}</div>' if run.error else ""
        lines.append(f'<tr data-run="{escape(run.id)}"><td>{run_link(run.id)}</td><td>{status_badge(run.status)}{error}</td>'
                     f'<td class="wrap">{escape(spec.scenario)}</td>'
                     f'<td class="wrap">{escape(", ".join(spec.robots) or "any")}</td>'
                     f'<td>{spec.iterations} × {spec.executions}</td><td class="bar-cell">{progress_bar(run)}</td>'
                     f'<td>{policy}</td><td>{when(run.created_at)}</td></tr>')
    body = (f'{head}<p class="muted">Newest first. A run trains a policy on a learner; its page follows it live.</p>'
            '<div class="card"><table class="runs"><thead><tr><th>run</th><th>status</th><th>scenario</th>'
            '<th>robots</th><th>iterations × executions</th><th>progress</th><th>policy</th><th>created (UTC)</th>'
            f'</tr></thead><tbody>{"".join(lines)}</tbody></table></div>')
    return page("Runs", body)


def run_facts(run: StoredRun) -> str:
    spec = run.request
    warm = (f'<a href="/ui/policies/{spec.warm_start}">policy {spec.warm_start}</a>' if isinstance(spec.warm_start, int)
            else escape(spec.warm_start or "none"))
    items = [
        ("scenario", escape(spec.scenario)), ("robots", escape(", ".join(spec.robots) or "any serving the scenario")),
        ("iterations × executions", f"{spec.iterations} × {spec.executions}"), ("seed", str(spec.seed)),
        ("link profile", escape(spec.link_profile or "as the robots have it")), ("warm start from", warm),
        ("learner", escape(run.learner or "none yet")), ("created (UTC)", when(run.created_at)),
        ("started (UTC)", when(run.started_at) or "not yet"), ("finished (UTC)", when(run.finished_at) or "not yet"),
    ]
    return '<dl class="facts">' + "".join(f"<div><dt>{escape(k)}</dt><dd>{v}</dd></div>" for k, v in items) + "</dl>"


def axis_end(run: StoredRun, iterations: list[int]) -> int:
    """Where a run's iteration axis ends: a quarter past the newest point, so that the curves of a run that
    trains go on to the right and still fill the plot early on; at most the run's total."""
    return min(run.total, round(1.25 * iterations[-1])) if iterations else run.total


def run_theta_plot(run: StoredRun, iterations: list[int], history: list[tuple[float, float, float]]) -> str:
    return theta_figure(iterations, history, x_label=RUN_X_LABEL, last=axis_end(run, iterations),
                        empty="No theta reported yet: the learner sends it with its progress.")


def run_page(run: StoredRun, iterations: list[int], history: list[tuple[float, float, float]]) -> str:
    active = run.status in ACTIVE
    outcome = ""
    if run.policy_id is not None:
        outcome = (f'<p class="outcome">It produced <a href="/ui/policies/{run.policy_id}">policy {run.policy_id}</a>; '
                   "its page has the whole theta history, the state graph and Table I.</p>")
    if run.error:
        outcome += f'<p class="error-line">{escape(run.error)}</p>'
    live = ('<p class="muted live-note">Live: this page asks the gateway every 2 s while the run trains.</p>'
            if active else "")
    # data-run and data-status are what web/run_live.html reads: values, never code
    body = f"""
<p class="muted"><a href="/ui/runs">← all runs</a></p>
<h1>Run <span class="mono">{escape(run.id)}</span></h1>
<div id="live-run" data-run="{escape(run.id)}" data-status="{escape(run.status)}">
<p>{status_badge(run.status)} <span class="poll-problem"></span></p>
<div class="run-progress">{progress_bar(run)}</div>
{outcome}
</div>
{run_facts(run)}
<p class="links"><a href="/runs/{path_part(run.id)}">run (JSON)</a><a href="/runs/{path_part(run.id)}/theta">theta (JSON)</a></p>
<h2>Convergence of θ</h2>
<p class="caption">The mean of θ over the run's executions as its learner reported it (at most 500 points, thinned
evenly as the run goes on).</p>{live}
<div class="card" id="run-theta">{run_theta_plot(run, iterations, history)}</div>
"""
    return page(f"Run {run.id}", body, script("run_live.html") if active else "")
