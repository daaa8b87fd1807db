"""MkDocs hook: the scene and measurement file references generated from vlab's own schemas
(each key's type, default, allowed range and meaning as the validator reads them), so that
nothing is written twice.  A page asks for a table with a marker line:

* ``<!-- vlab:scenes -->``: every registered scene kind and its keys;
* ``<!-- vlab:measurement-header -->``: the measurement file's header keys.
"""

from __future__ import annotations


def _cell(text) -> str:
    return str(text).replace("|", "\\|").replace("\n", " ")


def _rows(schema: dict, prefix: str = "") -> list[str]:
    from vlab.io.config import REQUIRED, Field

    rows = []
    for key, f in schema.items():
        path = f"{prefix}{key}"
        if isinstance(f, dict):
            rows += _rows(f, path + ".")
            continue
        if not isinstance(f, Field):
            continue
        default = "(required)" if f.default is REQUIRED else repr(f.default)
        rows.append(f"| `{path}` | {f.type} | {_cell(default)} | {_cell(f.allowed())} | {_cell(f.doc)} |")
    return rows


def scenes_markdown() -> str:
    from vlab.scenes import KINDS

    out = []
    for name, kind in KINDS.items():
        out += [f"## `{name}`", "", _cell(kind.doc), "", "| key | type | default | allowed | meaning |"]
        out += ["| --- | --- | --- | --- | --- |", *_rows(kind.schema()), ""]
    return "\n".join(out)


def measurement_markdown() -> str:
    from vlab.rig.measurements import HEADER_KEYS

    out = ["| header key | required | allowed |", "| --- | --- | --- |"]
    out += [
        f"| `{k}` | {'yes' if req else 'no'} | {_cell(allowed)} |"
        for k, (req, allowed) in HEADER_KEYS.items()
    ]
    return "\n".join(out)


MARKERS = {"<!-- vlab:scenes -->": scenes_markdown, "<!-- vlab:measurement-header -->": measurement_markdown}


def on_page_markdown(markdown: str, page, config, files) -> str:  # noqa: ARG001 - MkDocs' signature
    for marker, make in MARKERS.items():
        if marker in markdown:
            markdown = markdown.replace(marker, make())
    return markdown
