"""MkDocs hooks (``mkdocs.yml``, ``hooks:``): the guide's generated pages.

A page asks for a generated part with a marker line, replaced at build time:

``<!-- generated: request -->``
    Tables of every field of :class:`shadowgt.JobRequest`, from
    ``JobRequest.model_json_schema()`` (``docs/request.md``).
``<!-- generated: http-api -->``
    Every route of the API with its parameters, body and answers, from the OpenAPI
    document of ``service.app.create_app(...)`` (``docs/http-api.md``).
``<!-- generated: settings -->``
    Every environment variable :class:`shadowgt.settings.Settings` reads, with its
    default and bounds (``docs/operations.md``).

Nothing here is written by hand about a field or a route: a field added to the
models or a route added to the app appears in the guide at the next build.
"""

from __future__ import annotations

import json
import re
import tempfile

MARKER = re.compile(r"^<!-- generated: ([a-z-]+) -->$", re.M)
REQUEST_PAGE = "request.md"


# ---------------------------------------------------------------------------
# text


def prose(text: str | None) -> str:
    """A docstring or schema description as one Markdown table cell: RST roles and literals made Markdown."""
    if not text:
        return ""
    text = re.sub(r":(?:class|func|data|attr|meth|mod|obj):`~?([^`]+)`", lambda m: f"`{m.group(1).split('.')[-1]}`", text)
    text = re.sub(r"``([^`]+)``", r"`\1`", text)
    paragraphs = [" ".join(p.split()) for p in re.split(r"\n\s*\n", text.strip())]
    return "<br>".join(p for p in paragraphs if p).replace("|", "\\|")


def anchor(name: str) -> str:
    return re.sub(r"[^a-z0-9]+", "-", name.lower()).strip("-")


def code(value) -> str:
    text = json.dumps(value, ensure_ascii=False)
    if len(text) > 60:
        text = text[:57] + "…"
    return "`" + text.replace("|", "\\|") + "`"


# ---------------------------------------------------------------------------
# JSON schema → Markdown


class SchemaText:
    """Renders JSON-schema nodes as short Markdown, linking ``$ref`` s with ``link(name)``."""

    def __init__(self, defs: dict, link):
        self.defs = defs
        self.link = link

    def ref_name(self, node: dict) -> str:
        return node["$ref"].rsplit("/", 1)[-1]

    def type_of(self, node: dict) -> str:
        if not node:
            return "any"
        if "$ref" in node:
            name = self.ref_name(node)
            target = self.defs.get(name, {})
            if "enum" in target:
                return " or ".join(code(v) for v in target["enum"])
            return f"[{name}]({self.link(name)})"
        if "const" in node:
            return code(node["const"])
        if "enum" in node:
            return " or ".join(code(v) for v in node["enum"])
        for key in ("anyOf", "oneOf", "allOf"):
            if key in node:
                options = [o for o in node[key] if o.get("type") != "null"]
                nullable = len(options) < len(node[key])
                text = " or ".join(self.type_of(o) for o in options) or "null"
                return text + (" or null" if nullable else "")
        kind = node.get("type")
        if isinstance(kind, list):
            return " or ".join(kind)
        if kind == "array":
            return self.array(node)
        if kind == "object":
            extra = node.get("additionalProperties")
            if isinstance(extra, dict) and extra:
                return f"object of {self.type_of(extra)}"
            return "object"
        if kind == "string" and node.get("format"):
            return f"string ({node['format']})"
        return kind or "any"

    def array(self, node: dict) -> str:
        lo, hi = node.get("minItems"), node.get("maxItems")
        items = node.get("items")
        if "prefixItems" in node:
            return "[" + ", ".join(self.type_of(i) for i in node["prefixItems"]) + "]"
        of = self.type_of(items) if isinstance(items, dict) else "any"
        if lo is not None and lo == hi:
            return f"{lo} × {of}"
        if lo is None and hi is None:
            return f"list of {of}"
        return f"list ({lo or 0}–{hi if hi is not None else '…'}) of {of}"

    def limits(self, node: dict) -> str:
        """Bounds of a value (numbers, lengths, patterns), looked for through anyOf and arrays."""
        out = []
        for key in ("anyOf", "oneOf"):
            for o in node.get(key, []):
                text = self.limits(o)
                if text:
                    out.append(text)
        if node.get("type") == "array" and isinstance(node.get("items"), dict):
            inner = self.limits(node["items"])
            if inner:
                out.append(f"each {inner}")
        signs = (("minimum", "≥"), ("exclusiveMinimum", ">"), ("maximum", "≤"), ("exclusiveMaximum", "<"))
        out += [f"{s} {node[k]:g}" if isinstance(node[k], (int, float)) else f"{s} {node[k]}" for k, s in signs if k in node]
        if "minLength" in node:
            out.append(f"≥ {node['minLength']} characters")
        if "maxLength" in node:
            out.append(f"≤ {node['maxLength']} characters")
        if "pattern" in node:
            out.append(f"matches `{node['pattern']}`")
        return ", ".join(out)

    def object_table(self, node: dict) -> str:
        props = node.get("properties") or {}
        if not props:
            return "_No fields._" if node.get("type") == "object" else f"{self.type_of(node)}"
        required = set(node.get("required", []))
        rows = ["| field | type | default | limits | meaning |", "| --- | --- | --- | --- | --- |"]
        for name, p in props.items():
            default = "**required**" if name in required else (code(p["default"]) if "default" in p else "optional")
            rows.append(f"| `{name}` | {self.type_of(p)} | {default} | {self.limits(p)} | "
                        f"{prose(p.get('description') or self.inner_description(p))} |")
        extra = "" if node.get("additionalProperties", True) is not False else "\n\nNo other field is accepted."
        return "\n".join(rows) + extra

    def inner_description(self, node: dict) -> str:
        for o in node.get("anyOf", []):
            if o.get("description"):
                return o["description"]
        return ""


def reachable(schema: dict, defs: dict, start: list[str]) -> list[str]:
    """Definition names reached from ``start`` (their order of first reference)."""
    seen: list[str] = []

    def walk(node):
        if isinstance(node, dict):
            ref = node.get("$ref")
            if ref:
                name = ref.rsplit("/", 1)[-1]
                if name not in seen and name in defs:
                    seen.append(name)
                    walk(defs[name])
            for v in node.values():
                walk(v)
        elif isinstance(node, list):
            for v in node:
                walk(v)

    for name in start:
        if name not in seen:
            seen.append(name)
        walk(defs.get(name, schema))
    return seen


def section(name: str, node: dict, text: SchemaText, level: int = 3) -> str:
    head = f"{'#' * level} {name} {{#{anchor(name)}}}"
    if "enum" in node:
        body = "One of " + ", ".join(code(v) for v in node["enum"]) + "."
    else:
        body = text.object_table(node)
    desc = prose(node.get("description")).replace("<br>", "\n\n").replace("\\|", "|")
    return "\n\n".join(x for x in (head, desc, body) if x)


# ---------------------------------------------------------------------------
# the generated parts


def request_reference() -> str:
    from shadowgt import JobRequest

    schema = JobRequest.model_json_schema()
    defs = dict(schema.get("$defs", {}))
    defs["JobRequest"] = {k: v for k, v in schema.items() if k != "$defs"}
    text = SchemaText(defs, lambda n: f"#{anchor(n)}")
    names = reachable(schema, defs, ["JobRequest"])
    return "\n\n".join(section(n, defs[n], text) for n in names if "enum" not in defs[n])


def openapi_document() -> dict:
    from service.app import create_app
    from shadowgt.settings import Settings

    with tempfile.TemporaryDirectory(prefix="shadowgt-docs-") as d:
        # The app connects to Redis only when a route uses it; building the document uses none.
        settings = Settings(REDIS_URL="redis://127.0.0.1:1/0", SHADOWGT_DATA_DIR=d)
        return create_app(settings).openapi()


def request_schema_names() -> set[str]:
    from shadowgt import JobRequest

    return set(JobRequest.model_json_schema().get("$defs", {})) | {"JobRequest"}


def http_api() -> str:
    doc = openapi_document()
    schemas = doc.get("components", {}).get("schemas", {})
    in_request = request_schema_names()

    def link(name: str) -> str:
        return f"{REQUEST_PAGE}#{anchor(name)}" if name in in_request else f"#schema-{anchor(name)}"

    text = SchemaText(schemas, link)
    by_tag: dict[str, list[str]] = {}
    for path, ops in doc["paths"].items():
        for method, op in ops.items():
            by_tag.setdefault((op.get("tags") or ["other"])[0], []).append(operation(method, path, op, text, schemas))
    out = []
    for tag in sorted(by_tag, key=lambda t: (t != "jobs", list(by_tag).index(t))):
        out.append(f"## {tag.capitalize()} {{#{anchor(tag)}}}")
        out.extend(by_tag[tag])
    refs = sorted(set(re.findall(r"#/components/schemas/([^\"]+)", json.dumps(doc["paths"]))))
    names = [n for n in reachable({}, schemas, refs) if n not in in_request and not n.startswith("Body_")]
    if names:
        out.append("## Schemas {#schemas}")
        out.append(f"Bodies and answers of the routes above. The job request and its parts are on [the request page]({REQUEST_PAGE}).")
        for n in sorted(names):
            node = schemas[n]
            out.append(section(n, node, text).replace(f"{{#{anchor(n)}}}", f"{{#schema-{anchor(n)}}}", 1))
    return "\n\n".join(out)


def operation(method: str, path: str, op: dict, text: SchemaText, schemas: dict) -> str:
    parts = [f"### `{method.upper()} {path}` {{#{anchor(method + ' ' + path)}}}"]
    summary = op.get("summary", "")
    desc = prose(op.get("description")).replace("<br>", "\n\n").replace("\\|", "|")
    parts.append(f"**{summary}.** {desc}".strip())
    params = op.get("parameters") or []
    if params:
        rows = ["| parameter | in | type | required | limits | meaning |", "| --- | --- | --- | --- | --- | --- |"]
        for p in params:
            s = p.get("schema", {})
            default = f"(default {code(s['default'])})" if "default" in s else ""
            meaning = " ".join(x for x in (prose(p.get("description") or s.get("description")), default) if x)
            rows.append(f"| `{p['name']}` | {p['in']} | {text.type_of(s)} | {'yes' if p.get('required') else 'no'} | "
                        f"{text.limits(s)} | {meaning} |")
        parts.append("\n".join(rows))
    body = op.get("requestBody")
    if body:
        for media, content in body.get("content", {}).items():
            s = content.get("schema", {})
            if media == "multipart/form-data" and "$ref" in s:
                target = schemas.get(text.ref_name(s), {})
                parts.append(f"**Body** (`{media}`{', required' if body.get('required') else ''}), its form fields:\n\n"
                             + text.object_table(target))
            else:
                parts.append(f"**Body** (`{media}`{', required' if body.get('required') else ''}): {text.type_of(s)}")
    rows = ["| status | meaning | body |", "| --- | --- | --- |"]
    for status, r in sorted(op.get("responses", {}).items()):
        bodies = [f"{text.type_of(c.get('schema', {})) if c.get('schema') else 'bytes'} (`{m}`)"
                  for m, c in (r.get("content") or {}).items()]
        headers = [f"header `{h}`: {prose(v.get('description'))}" for h, v in (r.get("headers") or {}).items()]
        rows.append(f"| {status} | {prose(r.get('description'))} | {'; '.join(bodies + headers)} |")
    parts.append("**Answers**\n\n" + "\n".join(rows))
    return "\n\n".join(parts)


def constant_docstrings(module) -> dict[str, str]:
    """``NAME = value`` then a string: that string, for each module-level constant (how settings.py documents them)."""
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(module))
    out = {}
    for first, second in zip(tree.body, tree.body[1:]):
        if (isinstance(first, ast.Assign) and len(first.targets) == 1 and isinstance(first.targets[0], ast.Name)
                and isinstance(second, ast.Expr) and isinstance(second.value, ast.Constant)
                and isinstance(second.value.value, str)):
            out[first.targets[0].id] = second.value.value
    return out


def field_defaults(cls) -> dict[str, str]:
    """The constant (or factory function) each field of ``cls`` takes its default from, by field name."""
    import ast
    import inspect

    out = {}
    for node in ast.parse(inspect.getsource(cls)).body[0].body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.value, ast.Call):
            for kw in node.value.keywords:
                if kw.arg in ("default", "default_factory") and isinstance(kw.value, ast.Name):
                    out[node.target.id] = kw.value.id
    return out


def settings_table() -> str:
    import shadowgt.settings as settings_module
    from shadowgt.settings import Settings

    # A field without a description of its own is described by the constant its default comes from.
    docs = constant_docstrings(settings_module)
    sources = field_defaults(Settings)

    schema = Settings.model_json_schema(by_alias=True)
    rows = ["| variable | type | default | limits | meaning |", "| --- | --- | --- | --- | --- |"]
    text = SchemaText(schema.get("$defs", {}), lambda n: "#")
    for name, field in Settings.model_fields.items():
        alias = field.alias or name.upper()
        node = schema["properties"].get(alias, {})
        if field.default_factory is not None:
            default = f"computed (`{field.default_factory.__name__}`)"
        else:
            default = code(str(field.default) if field.default is not None and not isinstance(field.default, (int, float, bool, str))
                           else field.default) if field.default is not None else "unset"
        source = sources.get(name)
        meaning = field.description or docs.get(source) or (
            getattr(getattr(settings_module, source, None), "__doc__", None) if source else None)
        rows.append(f"| `{alias}` | {text.type_of(node)} | {default} | {text.limits(node)} | {prose(meaning)} |")
    return "\n".join(rows)


GENERATORS = {"request": request_reference, "http-api": http_api, "settings": settings_table}


def on_page_markdown(markdown: str, page, config, files) -> str:
    def replace(m: re.Match) -> str:
        name = m.group(1)
        if name not in GENERATORS:
            raise ValueError(f"{page.file.src_uri}: no generator named {name!r} (known: {', '.join(GENERATORS)})")
        return GENERATORS[name]()

    return MARKER.sub(replace, markdown)
