"""The HTML pages' frame and the list of policies; each other page has its module (pages_*.py).

Everything a person or a learner chose (names, tags, aliases, run ids, errors) goes through
``escape``, in text and in attributes alike; scripts get such values from data attributes, never
from code written here.
"""

from __future__ import annotations

from functools import cache
from html import escape
from importlib import resources
from string import Template
from urllib.parse import quote

from .storage import Labels, PolicyMeta

MAX_COMPARE = 6  # policies on one comparison page: the colours stay apart, the tables readable


@cache
def _asset(name: str) -> str:
    return resources.files("tendril.api").joinpath("web", name).read_text()


def script(name: str) -> str:
    """A page script, kept in web/ as an HTML fragment (a <script> element) beside the page itself."""
    return _asset(name)


def page(title: str, body: str, scripts: str = "") -> str:
    return Template(_asset("page.html")).substitute(title=escape(title), style=_asset("style.css"), body=body,
                                                    scripts=scripts)


def when(stamp: str | None) -> str:
    """A stored UTC time as a person reads it, to the second."""
    return "" if stamp is None else escape(stamp[:19].replace("T", " "))


def path_part(value: str) -> str:
    """A value as one segment of a URL path, escaped for an attribute too."""
    return escape(quote(value, safe=""))


def badges(labels: Labels) -> str:
    return "".join(f'<span class="badge alias">{escape(a)}</span>' for a in labels.aliases) + "".join(
        f'<span class="badge">{escape(t)}</span>' for t in labels.tags)


def not_found_page(what: str) -> str:
    """A 404 a person reads: what is missing, and the way back."""
    return page("Not found", f'<h1>Not found</h1><p class="empty">{escape(what)} is not stored here. '
                             '<a href="/">All policies</a></p>')


def error_page(title: str, what: str) -> str:
    """A request the page cannot answer as asked (a 400), said in one sentence, with the way back."""
    return page(title, f'<h1>{escape(title)}</h1><p class="empty">{escape(what)} <a href="/">All policies</a></p>')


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
    lines = [f'<tr><td class="pick"><input type="checkbox" name="ids" value="{m.id}" '
             f'aria-label="compare policy {m.id}"></td>'
             f'<td><a href="/ui/policies/{m.id}">{m.id}</a></td><td class="wrap">{escape(m.scenario)}</td>'
             f'<td class="wrap">{escape(m.robot.replace(",", ", "))}</td><td>v{m.version}</td>'
             f'<td class="wrap">{badges(labels)}</td>'
             f'<td class="mono clip" title="{escape(m.run_id)}">{escape(m.run_id)}</td><td>{when(m.created_at)}</td>'
             f'<td class="mono" title="{escape(m.checksum)}">{escape(m.checksum[7:19])}</td></tr>'
             for m, labels in rows]
    # A plain GET form: ticking policies and pressing the button needs no script (?ids=1&ids=2).
    body = ('<h1>Policies</h1><p class="muted">Newest first. Each version is immutable; aliases move. '
            f'Tick 2 to {MAX_COMPARE} policies to compare them.</p>'
            '<form method="get" action="/ui/compare" class="compare-form"><div class="card">'
            '<table class="policies"><thead><tr><th class="pick">compare</th><th>id</th><th>scenario</th><th>robot</th>'
            '<th>version</th><th>aliases · tags</th><th>run</th><th>created (UTC)</th><th>sha256</th></tr></thead>'
            f'<tbody>{"".join(lines)}</tbody></table></div>'
            '<p><button type="submit">Compare the ticked policies</button></p></form>')
    return page("Policies", body)
