"""What a mesh file will cost to read, counted from its header, its lines or its glTF JSON before any parser runs.

A mesh parser's cost follows what the file *says* it holds, not its size in
bytes: a 3 MB GLB of 60,000 nodes all instancing one triangle is flattened by
trimesh into 60,000 copies (80 s, 1.8 GB); one OBJ face line of 3,000,000
vertices is fanned into 3,000,000 triangles. :func:`count_mesh` reads what the
file declares, cheaply, and refuses (:class:`~shadowgt.assets.AssetError`,
``status`` 413) a file over the bounds before trimesh sees it:

* **glb**: the JSON chunk. The scene graph is walked from the scenes' root
  nodes counting every *instance* (a node reached along two paths counts
  twice; a cycle never ends the walk, so it meets the bound), at most
  ``max_instances``; each instance adds its mesh's triangles (from the
  ``indices`` accessor's count, or ``POSITION``'s without indices; triangle
  strips and fans count − 2). Every accessor must fit its buffer view and every
  view its buffer, and the accessors together may declare at most
  ``max_accessor_bytes``.
* **obj**: each ``f`` line of k vertices is k − 2 triangles.
* **off**, ASCII **ply**: the header's face count, then each face line's
  vertex count k (k − 2 triangles).
* binary **ply**: the header's face count (faces of more than three vertices
  are bounded by the parse's own limits, :mod:`shadowgt.bounded`).
* **stl**: binary, the header's count; ASCII, the ``endfacet`` lines.

The count is an upper bound of what trimesh makes (it may drop degenerate
faces); :func:`shadowgt.assets.parse_asset` checks the parsed mesh again.
"""

from __future__ import annotations

import json
import re
import struct
from dataclasses import dataclass

from shadowgt import settings as limits

GLB_JSON_CHUNK = 0x4E4F534A
GLB_BIN_CHUNK = 0x004E4942
_COMPONENT_BYTES = {5120: 1, 5121: 1, 5122: 2, 5123: 2, 5125: 4, 5126: 4}
_TYPE_COMPONENTS = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4, "MAT2": 4, "MAT3": 9, "MAT4": 16}


@dataclass(frozen=True)
class MeshCount:
    """What a mesh file declares."""

    triangles: int
    """Triangles after fanning polygons (an upper bound of the parsed mesh's)."""
    instances: int = 1
    """glTF node instances in the scene graph (1 for the other formats)."""


class MeshCountError(ValueError):
    """A file whose declared contents pass a bound (``status`` 413) or make no sense (422)."""

    def __init__(self, msg: str, status: int = 413):
        super().__init__(msg)
        self.msg, self.status = msg, status

    def __reduce__(self):
        return type(self), (self.msg, self.status)


def count_mesh(data: bytes, fmt: str, *, max_triangles: int = limits.MAX_MESH_TRIANGLES,
               max_instances: int = limits.MAX_GLB_NODE_INSTANCES,
               max_accessor_bytes: int = limits.MAX_GLB_ACCESSOR_BYTES) -> MeshCount:
    """Count what the mesh file ``data`` of format ``fmt`` declares, refusing it over the bounds.

    Raises
    ------
    MeshCountError
        413 naming the bound passed (triangles, node instances, accessor bytes); 422 for a
        header or glTF document that cannot be read.
    """
    if fmt == "glb":
        return _count_glb(data, max_triangles, max_instances, max_accessor_bytes)
    counter = {"obj": _count_obj, "off": _count_off, "ply": _count_ply, "stl": _count_stl}[fmt]
    n = counter(data, max_triangles)
    _check_triangles(n, max_triangles)
    return MeshCount(n)


def _check_triangles(n: int, max_triangles: int) -> None:
    if n > max_triangles:
        raise MeshCountError(f"the mesh has {n} triangles, over the limit of {max_triangles} (max_mesh_triangles; "
                             "counted before parsing)")


# --- text and binary formats -------------------------------------------------------------

def _count_obj(data: bytes, max_triangles: int) -> int:
    n = 0
    for m in re.finditer(rb"(?m)^[ \t]*f[ \t]+([^\r\n]*)", data):
        n += max(len(m.group(1).split()) - 2, 0)
    return n


def _content_lines(text: bytes):
    for line in text.splitlines():
        line = line.split(b"#", 1)[0].strip()
        if line:
            yield line


def _face_lines(lines, faces: int, max_triangles: int) -> int:
    n = 0
    for _ in range(faces):
        line = next(lines, None)
        if line is None:
            break
        try:
            k = int(line.split(None, 1)[0])
        except ValueError:
            raise MeshCountError("a face line does not start with its vertex count", 422) from None
        n += max(k - 2, 0)
    return n


def _count_off(data: bytes, max_triangles: int) -> int:
    lines = _content_lines(data)
    head = next(lines, b"")
    counts = head.split()[1:] if head.split()[:1] and head.split()[0].endswith(b"OFF") else []
    if not counts:
        counts = next(lines, b"").split()
    try:
        vertices, faces = int(counts[0]), int(counts[1])
    except (IndexError, ValueError):
        raise MeshCountError("the OFF header has no vertex and face counts", 422) from None
    if vertices < 0 or faces < 0:
        raise MeshCountError("the OFF header's counts are negative", 422)
    _check_triangles(faces, max_triangles)
    for _ in range(vertices):
        if next(lines, None) is None:
            break
    return max(faces, _face_lines(lines, faces, max_triangles))


def _ply_header(data: bytes) -> tuple[str, list[tuple[bytes, int]], int]:
    end = data.find(b"end_header")
    if end < 0:
        raise MeshCountError("the PLY header has no end_header", 422)
    body = data.find(b"\n", end) + 1
    fmt, elements = "", []
    for line in data[:end].splitlines():
        parts = line.split()
        if parts[:1] == [b"format"] and len(parts) > 1:
            fmt = parts[1].decode("ascii", "replace")
        elif parts[:1] == [b"element"] and len(parts) == 3:
            try:
                elements.append((parts[1], int(parts[2])))
            except ValueError:
                raise MeshCountError("a PLY element count is not a number", 422) from None
    return fmt, elements, body


def _count_ply(data: bytes, max_triangles: int) -> int:
    fmt, elements, body = _ply_header(data)
    faces = sum(n for name, n in elements if name == b"face")
    _check_triangles(faces, max_triangles)
    if fmt != "ascii":
        return faces
    lines = _content_lines(data[body:])
    for name, n in elements:
        if name == b"face":
            return max(faces, _face_lines(lines, n, max_triangles))
        for _ in range(n):
            next(lines, None)
    return faces


def _count_stl(data: bytes, max_triangles: int) -> int:
    if len(data) >= 84 and 84 + 50 * int.from_bytes(data[80:84], "little") == len(data):
        return int.from_bytes(data[80:84], "little")
    return data.lower().count(b"endfacet")


# --- glTF binary ---------------------------------------------------------------------------

def _glb_document(data: bytes) -> tuple[dict, int]:
    """The GLB's JSON document and the length of its BIN chunk (0 when it has none)."""
    if len(data) < 20:
        raise MeshCountError("the GLB file is truncated (no header)", 422)
    _, _, length = struct.unpack_from("<4sII", data, 0)
    chunk_len, chunk_type = struct.unpack_from("<II", data, 12)
    if chunk_type != GLB_JSON_CHUNK or 20 + chunk_len > len(data):
        raise MeshCountError("the GLB file's first chunk is not a whole JSON chunk", 422)
    try:
        doc = json.loads(data[20:20 + chunk_len])
    except (ValueError, RecursionError) as e:
        raise MeshCountError(f"the GLB file's JSON cannot be read ({type(e).__name__})", 422) from None
    if not isinstance(doc, dict):
        raise MeshCountError("the GLB file's JSON is not an object", 422)
    bin_len, at = 0, 20 + ((chunk_len + 3) & ~3)
    if at + 8 <= len(data):
        n, t = struct.unpack_from("<II", data, at)
        if t == GLB_BIN_CHUNK:
            bin_len = min(n, len(data) - at - 8)
    return doc, bin_len


def _items(doc: dict, key: str) -> list:
    v = doc.get(key, [])
    if not isinstance(v, list):
        raise MeshCountError(f"the glTF {key!r} is not a list", 422)
    return v


def _index(v, n: int, what: str) -> int:
    if type(v) is not int or not 0 <= v < n:
        raise MeshCountError(f"the glTF refers to {what} {v!r}, which it does not have", 422)
    return v


def _count_int(v, what: str) -> int:
    if type(v) is not int or v < 0:
        raise MeshCountError(f"the glTF {what} is not a count", 422)
    return v


def _accessor_bytes(doc: dict, bin_len: int, max_accessor_bytes: int) -> list[int]:
    """Each accessor's count, after checking it fits its buffer view, the views their buffers, and the
    GLB's own buffer (the one without a ``uri``) its BIN chunk."""
    buffers = _items(doc, "buffers")
    sizes = [_count_int(b.get("byteLength") if isinstance(b, dict) else None, "buffer byteLength") for b in buffers]
    for b, size in zip(buffers, sizes):
        if "uri" not in b and size > bin_len:
            raise MeshCountError(f"a glTF buffer declares {size} bytes; the file's BIN chunk holds {bin_len}", 422)
    views = _items(doc, "bufferViews")
    view_len = []
    for v in views:
        if not isinstance(v, dict):
            raise MeshCountError("a glTF buffer view is not an object", 422)
        b = _index(v.get("buffer"), len(buffers), "buffer")
        length = _count_int(v.get("byteLength"), "bufferView byteLength")
        offset = _count_int(v.get("byteOffset", 0), "bufferView byteOffset")
        if offset + length > sizes[b]:
            raise MeshCountError("a glTF buffer view runs past its buffer", 422)
        view_len.append(length)
    counts, total = [], 0
    for a in _items(doc, "accessors"):
        if not isinstance(a, dict):
            raise MeshCountError("a glTF accessor is not an object", 422)
        count = _count_int(a.get("count"), "accessor count")
        size = _COMPONENT_BYTES.get(a.get("componentType"), 4) * _TYPE_COMPONENTS.get(a.get("type"), 16)
        nbytes = count * size
        if "bufferView" in a:
            view = _index(a["bufferView"], len(views), "buffer view")
            if _count_int(a.get("byteOffset", 0), "accessor byteOffset") + nbytes > view_len[view]:
                raise MeshCountError("a glTF accessor runs past its buffer view", 422)
        total += nbytes
        if total > max_accessor_bytes:
            raise MeshCountError(f"the glTF accessors declare more than {max_accessor_bytes} bytes of data "
                                 "(max_glb_accessor_bytes): counted before parsing")
        counts.append(count)
    return counts


def _mesh_triangles(doc: dict, counts: list[int]) -> list[int]:
    out = []
    for mesh in _items(doc, "meshes"):
        prims = mesh.get("primitives", []) if isinstance(mesh, dict) else None
        if not isinstance(prims, list):
            raise MeshCountError("a glTF mesh has no list of primitives", 422)
        n = 0
        for p in prims:
            if not isinstance(p, dict) or not isinstance(p.get("attributes"), dict):
                raise MeshCountError("a glTF primitive has no attributes", 422)
            ref = p["indices"] if "indices" in p else p["attributes"].get("POSITION")
            k = counts[_index(ref, len(counts), "accessor")]
            mode = p.get("mode", 4)
            n += k // 3 if mode == 4 else max(k - 2, 0) if mode in (5, 6) else 0
        out.append(n)
    return out


def _count_glb(data: bytes, max_triangles: int, max_instances: int, max_accessor_bytes: int) -> MeshCount:
    doc, bin_len = _glb_document(data)
    counts = _accessor_bytes(doc, bin_len, max_accessor_bytes)
    per_mesh = _mesh_triangles(doc, counts)
    nodes = _items(doc, "nodes")
    scenes = _items(doc, "scenes")
    if scenes:
        roots = [r for s in scenes if isinstance(s, dict) for r in s.get("nodes", []) or []]
    else:
        children = {c for n in nodes if isinstance(n, dict) for c in n.get("children", []) or [] if type(c) is int}
        roots = [i for i in range(len(nodes)) if i not in children]
    stack = [_index(r, len(nodes), "node") for r in roots]
    instances = triangles = 0
    while stack:
        node = nodes[stack.pop()]
        instances += 1
        if instances > max_instances:
            raise MeshCountError(f"the glTF scene graph holds more than {max_instances} node instances "
                                 "(max_glb_node_instances): counted before parsing")
        if not isinstance(node, dict):
            raise MeshCountError("a glTF node is not an object", 422)
        if "mesh" in node:
            triangles += per_mesh[_index(node["mesh"], len(per_mesh), "mesh")]
            _check_triangles(triangles, max_triangles)
        kids = node.get("children", [])
        if not isinstance(kids, list):
            raise MeshCountError("a glTF node's children are not a list", 422)
        stack.extend(_index(c, len(nodes), "node") for c in kids)
    return MeshCount(triangles, instances)
