"""mkdocs hook: pages that cannot go stale, because they are generated from the code at build time.

Markers a page may hold (each on a line of its own):

* ``<!-- fieldsdk:cli -->``: every ``fieldsdk`` command's ``--help``, walking the click group;
* ``<!-- fieldsdk:plugins -->``: the built-in plugins with their config fields;
* ``<!-- fieldsdk:validity -->``: the validity reason codes;
* ``::: ?module.path``: an optional mkdocstrings block, kept only while the module exists;
* ``[[page.md|text]]`` (legacy, do not add more): a link that is plain text until the page
  exists. Pages use ordinary Markdown links ``[text](page.md)``, which work both when a
  ``docs/*.md`` file is read on its own and in the built site (``--strict`` checks them);
  ``tests/test_docs.py`` rejects the old form in the pages.

``on_config`` also drops nav entries whose page does not exist yet and lists the pages
nobody put in the nav under "More", so the site builds (``--strict``) at every stage.
"""

from __future__ import annotations

import importlib.util
import re
from pathlib import Path

import click

WIDTH = 76   # characters of help text: what fits a code block of the material theme
MARKER = re.compile(r"^<!-- fieldsdk:(\w+) -->$", re.M)
OPTIONAL_API = re.compile(r"^::: \?([\w.]+)\s*$", re.M)
SOFT_LINK = re.compile(r"\[\[([\w./-]+\.md)(?:#([\w-]+))?\|([^\]]+)\]\]")


# -- generated content (also used by tests/test_docs.py) ----------------------------------------
def walk_commands(group: click.Command | None = None, path: tuple[str, ...] = ("fieldsdk",)):
    """``(path, command)`` for the root group and every command and subgroup below it."""
    if group is None:
        from fieldsdk.cli import cli as group
    yield path, group
    if isinstance(group, click.Group):          # list_commands/get_command: the CLI loads its commands lazily
        ctx = click.Context(group, info_name=path[-1])
        for name in sorted(group.list_commands(ctx)):
            yield from walk_commands(group.get_command(ctx, name), path + (name,))


def command_help(path: tuple[str, ...], root: click.Command | None = None) -> str:
    """The ``--help`` text of the command at ``path`` (from the root group) as a terminal prints it.

    Contexts are chained through the real groups, so settings such as ``-h`` for help
    carry down as they do on the command line.
    """
    if root is None:
        from fieldsdk.cli import cli as root
    ctx = click.Context(root, info_name=path[0], terminal_width=WIDTH, max_content_width=WIDTH,
                        **root.context_settings)
    cmd = root
    for name in path[1:]:
        cmd = cmd.get_command(ctx, name)
        ctx = click.Context(cmd, info_name=name, parent=ctx, **cmd.context_settings)
    return cmd.get_help(ctx)


def cli_reference() -> str:
    parts = []
    for path, cmd in walk_commands():
        if len(path) == 1:
            continue
        name = " ".join(path)
        summary = (cmd.get_short_help_str(limit=200) or "").strip()
        parts.append(f"## `{name}`\n\n{summary}\n\n```text\n{command_help(path)}\n```\n")
    return f"```text\n{command_help(('fieldsdk',))}\n```\n\n" + "\n".join(parts)


def plugin_table() -> str:
    from fieldsdk.registry import BUILTIN_DIST, get_registry

    rows = ["| kind | name | what it does | config fields |", "| --- | --- | --- | --- |"]
    for info in get_registry().list():
        if info.package != BUILTIN_DIST:
            continue
        fields = []
        for fname, f in info.cls.Config.model_fields.items():
            default = "required" if f.is_required() else f"`{f.default!r}`"
            desc = f" {f.description}" if f.description else ""
            fields.append(f"`{fname}` = {default}{desc}".replace("|", "\\|"))
        desc = info.description.replace("|", "\\|")
        rows.append(f"| {info.kind} | `{info.name}` | {desc} | {'<br>'.join(fields) or '(none)'} |")
    return "\n".join(rows) + "\n"


def validity_table() -> str:
    import inspect

    from fieldsdk.core import validity
    from fieldsdk.core.validity import Invalid

    src = inspect.getsource(validity)
    doc = dict(re.findall(r"^\s+(\w+) = \d+\s+#: (.*)$", src, re.M))
    rows = ["| code | name | meaning |", "| --- | --- | --- |"]
    for member in Invalid:
        rows.append(f"| {int(member)} | `{member.name}` | {doc.get(member.name, 'valid' if member == 0 else '')} |")
    return "\n".join(rows) + "\n"


GENERATORS = {"cli": cli_reference, "plugins": plugin_table, "validity": validity_table}


def expand(markdown: str, docs_dir: Path) -> str:
    """Apply every marker of this module to one page's markdown."""
    def marker(m):
        if m.group(1) not in GENERATORS:
            raise ValueError(f"unknown docs marker '{m.group(0)}'; known: {', '.join(GENERATORS)}")
        return GENERATORS[m.group(1)]()

    markdown = MARKER.sub(marker, markdown)
    markdown = OPTIONAL_API.sub(lambda m: f"::: {m.group(1)}" if _module_exists(m.group(1)) else "", markdown)

    def soft(m):
        page, anchor, text = m.groups()
        if (docs_dir / page).is_file():
            return f"[{text}]({page}{'#' + anchor if anchor else ''})"
        return text
    return SOFT_LINK.sub(soft, markdown)


def _module_exists(name: str) -> bool:
    try:
        return importlib.util.find_spec(name) is not None
    except ModuleNotFoundError:
        return False


# -- nav --------------------------------------------------------------------------------------------
def _prune(nav, docs_dir: Path):
    out = []
    for item in nav:
        if isinstance(item, str):
            if (docs_dir / item).is_file() or "://" in item:
                out.append(item)
            continue
        (title, value), = item.items()
        if isinstance(value, list):
            sub = _prune(value, docs_dir)
            if sub:
                out.append({title: sub})
        elif "://" in value or (docs_dir / value).is_file():
            out.append({title: value})
    return out


def _listed(nav) -> set[str]:
    seen = set()
    for item in nav:
        value = item if isinstance(item, str) else next(iter(item.values()))
        if isinstance(value, list):
            seen |= _listed(value)
        else:
            seen.add(value)
    return seen


def on_config(config, **kwargs):
    docs_dir = Path(config["docs_dir"])
    if config.get("nav"):
        nav = _prune(config["nav"], docs_dir)
        listed = _listed(nav)
        extra = sorted(p.relative_to(docs_dir).as_posix() for p in docs_dir.rglob("*.md")
                       if p.relative_to(docs_dir).as_posix() not in listed
                       and not p.relative_to(docs_dir).parts[0].startswith(("hooks", "_")))
        if extra:
            nav.append({"More": [{_title(docs_dir / e): e} for e in extra]})
        config["nav"] = nav
    return config


def _title(page: Path) -> str:
    for line in page.read_text(encoding="utf-8").splitlines():
        if line.startswith("# "):
            return line[2:].strip()
    return page.stem.replace("-", " ").capitalize()


def on_page_markdown(markdown, page, config, files, **kwargs):
    return expand(markdown, Path(config["docs_dir"]))
