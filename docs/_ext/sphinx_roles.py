"""Griffe extension for the docs build: Sphinx roles in docstrings become cross-references.

oisac's docstrings are Google style but name other objects with Sphinx roles
(``:class:`~oisac.link.receiver.Receiver```, ``:meth:`for_kind```, ``:mod:`oisac.control.safety```).
mkdocstrings renders docstrings as Markdown, where a role would show as literal text. This
extension rewrites each role, once the package is loaded, into an *optional* autorefs
cross-reference: a link where the target is rendered in the API reference, plain code where it
is not (optional references never warn, so ``mkdocs build --strict`` stays clean).

Names are resolved as Python would see them from the docstring's object (its members, then its
parents' scopes, then the module's imports); a leading ``~`` shows only the last component, as in
Sphinx. The source files are not touched.
"""

from __future__ import annotations

import html
import re
from typing import Any

import griffe

ROLE = re.compile(r":(?:py:)?(?P<role>mod|class|meth|func|attr|data|exc|obj|const):`(?P<body>[^`]+)`")

LITERAL = re.compile(r"(?P<lead>[^\n]*?) ?::(?=\n\s*\n)")


def _resolve(obj: griffe.Object, name: str) -> str | None:
    """The full path of ``name`` as seen from ``obj``, or None."""
    if name.startswith("."):  # a relative module: from the package holding obj's module
        module = obj.module
        package = module.path if module.is_package else module.path.rpartition(".")[0]
        stripped = name.lstrip(".")
        ups = len(name) - len(stripped) - 1
        for _ in range(ups):
            package = package.rpartition(".")[0]
        return f"{package}.{stripped}" if stripped else package
    first, _, rest = name.partition(".")
    try:
        head = obj.resolve(first)
    except griffe.NameResolutionError:
        return name if "." in name else None  # already a full path, or unknown
    return f"{head}.{rest}" if rest else head


def _rewrite(obj: griffe.Object, text: str) -> str:
    def replace(match: re.Match[str]) -> str:
        body = match["body"].strip()
        explicit = re.fullmatch(r"(?P<title>.+?)\s*<(?P<target>[^>]+)>", body)
        if explicit:
            title, target = explicit["title"], explicit["target"]
        else:
            target = body.lstrip("~")
            title = target.rpartition(".")[2] if body.startswith("~") else target
        if match["role"] in ("meth", "func") and not title.endswith(")"):
            title += "()"
        path = _resolve(obj, target.rstrip("()"))
        code = f"<code>{html.escape(title)}</code>"
        if path is None:
            return code
        return f'<autoref identifier="{html.escape(path)}" optional>{code}</autoref>'

    text = ROLE.sub(replace, text)
    # a reST literal block ("...::" then an indented block) is a Markdown code block already
    return LITERAL.sub(lambda m: m["lead"] + ":" if m["lead"].rstrip() else "", text)


class SphinxRoles(griffe.Extension):
    """Rewrite Sphinx roles in every docstring of the loaded package."""

    def on_package(self, *, pkg: griffe.Module, **kwargs: Any) -> None:
        """Called once the whole package is loaded: every docstring is there to rewrite."""
        self._walk(pkg, set())

    def _walk(self, obj: griffe.Object, seen: set[str]) -> None:
        if obj.path in seen:
            return
        seen.add(obj.path)
        if obj.docstring is not None and ":" in obj.docstring.value:
            obj.docstring.value = _rewrite(obj, obj.docstring.value)
        for member in obj.members.values():
            if not member.is_alias:
                self._walk(member, seen)  # type: ignore[arg-type]
