"""A Sphinx extension: pdsc's docstrings write absolute values and norms as ``|x|``, plainly.

In reStructuredText ``|x|`` is a substitution reference, so a docstring that says
``|dq_s/dq_m| <= 25`` would not render. This extension escapes each ``|`` of a
docstring's prose (outside inline literals, literal blocks, doctests and tables)
before numpydoc reads it, so that the docstrings stay as readable in the source as
on the site.
"""

import re

__all__ = ["escape_bars", "setup"]

_LITERAL = re.compile(r"(``.*?``|`[^`]*`)")


def _escape_line(line: str) -> str:
    parts = _LITERAL.split(line)
    return "".join(p if i % 2 else re.sub(r"(?<!\\)\|", r"\\|", p) for i, p in enumerate(parts))


def escape_bars(lines: list[str]) -> list[str]:
    """``lines`` with every prose ``|`` escaped (module docstring)."""
    out, literal_indent, doctest = [], None, False
    for line in lines:
        stripped = line.lstrip()
        indent = len(line) - len(stripped)
        if literal_indent is not None:
            if stripped and indent <= literal_indent:
                literal_indent = None
            else:
                out.append(line)
                continue
        if stripped.startswith(">>>"):
            doctest = True
        elif not stripped:
            doctest = False
        table = (stripped.startswith("|") and stripped.endswith("|") and stripped.count("|") >= 3) or \
            (stripped.startswith("+") and set(stripped) <= set("+-=| "))
        if doctest or table:
            out.append(line)
        else:
            out.append(_escape_line(line))
        if stripped.endswith("::"):
            literal_indent = indent
    return out


def _process(app, what, name, obj, options, lines):
    lines[:] = escape_bars(lines)


def setup(app):
    # Before numpydoc (priority 500), which reads the escaped text.
    app.connect("autodoc-process-docstring", _process, priority=100)
    return {"parallel_read_safe": True, "parallel_write_safe": True}
