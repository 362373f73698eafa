"""Griffe extension for the API reference (mkdocs.yml): Sphinx roles in docstrings become code.

The docstrings name objects the Sphinx way (:func:`advance`, :class:`Arm`); Markdown would show the
role as text, so ``:role:`name``` is rendered as `name`.
"""

from __future__ import annotations

import re

import griffe

_ROLE = re.compile(r":(?:py:)?(?:func|class|mod|meth|attr|data|obj|exc|const):`~?([^`]+)`")


def plain_roles(text: str) -> str:
    """text with every Sphinx cross-reference role replaced by an inline code span of its target."""
    return _ROLE.sub(r"`\1`", text)


class SphinxRoles(griffe.Extension):
    """Rewrites the docstring of every object griffe loads."""

    def on_instance(self, *, obj: griffe.Object, **kwargs) -> None:
        if obj.docstring is not None:
            obj.docstring.value = plain_roles(obj.docstring.value)
