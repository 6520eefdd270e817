"""Uploaded files a request refers to by id: 3D meshes and images, stored by content.

An asset's id is the SHA-256 of its bytes (hex), so the same file uploaded
twice is stored once. Meshes (OBJ, PLY, STL, OFF, binary glTF ``.glb``) are
read with trimesh and kept beside the original as ``mesh.npz`` (float64
vertices in metres, int32 triangles), so a worker never parses the file
again; images (PNG, JPEG) are checked with Pillow. Layout under
``SHADOWGT_DATA_DIR/assets``::

    <id>/data.<ext>        the uploaded bytes
    <id>/info.json         what :class:`AssetInfo` holds
    <id>/mesh.npz          meshes: vertices (N, 3) and triangles (M, 3)
    <id>/owners/<owner>    one empty file per API key owner that uploaded it

With API keys an asset belongs to each key that uploaded it; for any other key
it does not exist (:class:`AssetNotFound`, a 404 on the API).
"""

from __future__ import annotations

import hashlib
import io
import json
import re
import shutil
import warnings
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np

from shadowgt import settings as limits
from shadowgt.errors import JobNotFound, StorageError
from shadowgt.footprint import footprint_hulls
from shadowgt.meshcount import MeshCountError, count_mesh
from shadowgt.store import atomic_write

MESH_FORMATS = ("obj", "ply", "stl", "off", "glb")
IMAGE_FORMATS = ("png", "jpeg")
_ID = re.compile(r"[0-9a-f]{64}")  # as shadowgt.request.ASSET_ID
OPEN_OWNER = "_open"
"""Owner folder name of assets uploaded to a service without API keys."""
PARSE_PRELOAD = ("numpy", "trimesh", "PIL.Image", "shadowgt.assets")
"""What the bounded parses' fork server imports once (shadowgt.bounded)."""


class AssetError(ValueError):
    """An upload that is not a usable asset; ``loc`` names the field, ``status`` the HTTP answer (422 or 413)."""

    def __init__(self, msg: str, *, loc: tuple[str, ...] = ("file",), status: int = 422):
        super().__init__(msg)
        self.loc, self.msg, self.status = loc, msg, status

    def __reduce__(self):  # whole through a bounded process's pipe (pickle rebuilds from args alone)
        return _asset_error, (self.msg, self.loc, self.status)


def _asset_error(msg, loc, status):
    return AssetError(msg, loc=loc, status=status)


class AssetNotFound(JobNotFound):
    """No asset with that id (for this caller)."""


@dataclass
class AssetInfo:
    """What is known of a stored asset (the API's answer, less ``owners``)."""

    id: str
    kind: str
    """``"mesh"`` or ``"image"``."""
    format: str
    size_bytes: int
    vertices: int | None = None
    triangles: int | None = None
    bounds_m: list[list[float]] | None = None
    """Meshes: [[x0, y0, z0], [x1, y1, z1]] in the file's own axes, metres."""
    width_px: int | None = None
    height_px: int | None = None
    mode: str | None = None
    footprint_hull_m: dict | None = None
    """Meshes: the convex hull seen from above for each up axis (:mod:`shadowgt.footprint`); None for older records."""

    def public(self) -> dict:
        keys = ("id", "kind", "format", "size_bytes") + (
            ("vertices", "triangles", "bounds_m", "footprint_hull_m") if self.kind == "mesh" else ("width_px", "height_px", "mode"))
        return {k: getattr(self, k) for k in keys}


@dataclass
class ParsedAsset:
    info: AssetInfo
    vertices: np.ndarray | None = field(default=None, repr=False)
    triangles: np.ndarray | None = field(default=None, repr=False)


def is_asset_id(text: str) -> bool:
    return isinstance(text, str) and bool(_ID.fullmatch(text))


def sniff_format(data: bytes, filename: str | None = None) -> str | None:
    """The file's format from its first bytes (the name's extension only breaks ties)."""
    head = data[:512]
    ext = (Path(filename).suffix.lower().lstrip(".") if filename else "")
    ext = {"jpg": "jpeg", "gltf": "glb"}.get(ext, ext)
    if head.startswith(b"\x89PNG\r\n\x1a\n"):
        return "png"
    if head.startswith(b"\xff\xd8\xff"):
        return "jpeg"
    if head.startswith(b"glTF"):
        return "glb"
    if head.startswith(b"ply") and head[3:4] in (b"\n", b"\r"):
        return "ply"
    if re.match(rb"\s*[0-9]*OFF\b", head) or head.startswith(b"OFF"):
        return "off"
    if len(data) >= 84:
        n = int.from_bytes(data[80:84], "little")
        if 84 + 50 * n == len(data):
            return "stl"  # binary STL (its 80-byte header may even begin with "solid")
    if head.lstrip().lower().startswith(b"solid") and b"facet" in data[:4096].lower():
        return "stl"
    text = data[:65536]
    if re.search(rb"(?m)^\s*v\s+[-+0-9.a-zA-Z]", text) and (ext == "obj" or re.search(rb"(?m)^\s*f\s+\d", text)):
        return "obj"  # OBJ has no magic: vertex lines, and faces or the name
    return ext if ext in MESH_FORMATS + IMAGE_FORMATS else None


def parse_asset(data: bytes, filename: str | None = None, *, max_triangles: int = limits.MAX_MESH_TRIANGLES,
                max_image_pixels: int = limits.MAX_IMAGE_PIXELS) -> ParsedAsset:
    """Read and check an uploaded file.

    Parameters
    ----------
    data : bytes
        The file's bytes.
    filename : str, optional
        The uploaded name; its extension is used only when the bytes do not tell.
    max_triangles : int
        Largest mesh accepted (after triangulating its faces).
    max_image_pixels : int
        Largest image accepted (width × height).

    Returns
    -------
    ParsedAsset
        The :class:`AssetInfo` (without owners) and, for a mesh, its vertices
        (N, 3) float64 and triangles (M, 3) int32.

    Raises
    ------
    AssetError
        The file is empty, of an unknown kind, truncated or corrupt, a mesh
        with no triangles, non-finite or unreferenced-only vertices, or over a
        limit (``status`` 413 for size limits).
    """
    if not data:
        raise AssetError("the file is empty")
    fmt = sniff_format(data, filename)
    if fmt is None:
        raise AssetError("not a mesh (OBJ, PLY, STL, OFF, glTF binary .glb) nor an image (PNG, JPEG)")
    digest = hashlib.sha256(data).hexdigest()
    if fmt in IMAGE_FORMATS:
        return ParsedAsset(_parse_image(data, fmt, digest, max_image_pixels))
    try:
        count_mesh(data, fmt, max_triangles=max_triangles)  # what the file declares, before trimesh reads it
    except MeshCountError as e:
        raise AssetError(e.msg, status=e.status) from None
    return _parse_mesh(data, fmt, digest, max_triangles)


def parse_asset_bounded(data: bytes, filename: str | None = None, *, max_triangles: int = limits.MAX_MESH_TRIANGLES,
                        max_image_pixels: int = limits.MAX_IMAGE_PIXELS, cpu_s: float = limits.ASSET_PARSE_CPU_S,
                        memory_bytes: int = limits.ASSET_PARSE_MEMORY_BYTES,
                        timeout_s: float = limits.ASSET_PARSE_TIMEOUT_S) -> ParsedAsset:
    """:func:`parse_asset` in a bounded process (:func:`shadowgt.bounded.run_bounded`): what the API calls.

    A parse that reaches a bound (``cpu_s`` CPU seconds, ``memory_bytes`` of address space,
    ``timeout_s`` of wall-clock time) is an :class:`AssetError` with ``status`` 413: the file
    costs more to read than an upload may. The child writes no file.

    Raises
    ------
    AssetError
        As :func:`parse_asset`, and 413 for a bound reached (422 when the parser crashed).
    """
    from shadowgt.bounded import run_bounded
    from shadowgt.errors import BoundedProcessDied, BoundedProcessError

    try:
        return run_bounded(parse_asset, data, filename, kwargs={"max_triangles": max_triangles,
                                                                 "max_image_pixels": max_image_pixels},
                           cpu_s=cpu_s, memory_bytes=memory_bytes, timeout_s=timeout_s, file_bytes=0,
                           preload=PARSE_PRELOAD, what="reading the file")
    except BoundedProcessDied as e:
        raise AssetError(f"the file cannot be read: {e}") from None
    except BoundedProcessError as e:
        raise AssetError(f"{e}: the file costs more to read than an upload may (simplify the mesh, or "
                         "split it)", status=413) from None


def _parse_image(data: bytes, fmt: str, digest: str, max_pixels: int) -> AssetInfo:
    from PIL import Image

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("error", Image.DecompressionBombWarning)
            with Image.open(io.BytesIO(data)) as im:
                w, h = im.size
                if w * h > max_pixels:
                    raise AssetError(f"the image is {w}×{h} px, over the limit of {max_pixels} pixels", status=413)
                im.load()  # a truncated file fails here, not later in a worker
                mode = im.mode
    except (AssetError, MemoryError):
        raise
    except (Image.DecompressionBombError, Image.DecompressionBombWarning) as e:
        # Pillow refuses the size before our own check sees it: the same 413 (a size limit).
        raise AssetError(f"the image is over the limit of {max_pixels} pixels ({e})"[:300], status=413) from None
    except (OSError, ValueError, SyntaxError) as e:
        raise AssetError(f"the {fmt.upper()} image cannot be decoded ({type(e).__name__}: {e})"[:300]) from None
    return AssetInfo(id=digest, kind="image", format=fmt, size_bytes=len(data), width_px=w, height_px=h, mode=mode)


def _parse_mesh(data: bytes, fmt: str, digest: str, max_triangles: int) -> ParsedAsset:
    import trimesh

    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            loaded = trimesh.load(io.BytesIO(data), file_type=fmt, force="mesh", process=False,
                                  skip_materials=True)
    except MemoryError:
        raise  # a memory bound (shadowgt.bounded), not a corrupt file
    except Exception as e:  # trimesh raises whatever its readers raise on a corrupt file
        raise AssetError(f"the {fmt.upper()} file cannot be read as a mesh ({type(e).__name__}: {e})"[:300]) from None
    if not isinstance(loaded, trimesh.Trimesh):
        raise AssetError(f"the {fmt.upper()} file holds no triangle mesh")
    vertices = np.asarray(loaded.vertices, dtype=np.float64).reshape(-1, 3)
    faces = np.asarray(loaded.faces, dtype=np.int64).reshape(-1, 3)
    if len(faces) == 0:
        raise AssetError("the mesh has no triangles")
    if len(faces) > max_triangles:
        raise AssetError(f"the mesh has {len(faces)} triangles, over the limit of {max_triangles}", status=413)
    if not np.isfinite(vertices).all():
        raise AssetError("the mesh has non-finite (NaN or infinite) vertex coordinates")
    if faces.min() < 0 or faces.max() >= len(vertices):
        raise AssetError("the mesh's triangles refer to vertices it does not have")
    if np.abs(vertices).max() > limits.MAX_SCENE_EXTENT_M:
        raise AssetError(f"a vertex lies further than {limits.MAX_SCENE_EXTENT_M:g} m from the file's origin")
    used = vertices[np.unique(faces)]
    lo, hi = used.min(axis=0), used.max(axis=0)
    area = float(np.linalg.norm(np.cross(vertices[faces[:, 1]] - vertices[faces[:, 0]],
                                         vertices[faces[:, 2]] - vertices[faces[:, 0]]), axis=1).sum())
    if area <= 0.0:
        raise AssetError("every triangle of the mesh is degenerate (zero area)")
    info = AssetInfo(id=digest, kind="mesh", format=fmt, size_bytes=len(data), vertices=int(len(vertices)),
                     triangles=int(len(faces)), bounds_m=[lo.tolist(), hi.tolist()], footprint_hull_m=footprint_hulls(used))
    return ParsedAsset(info, vertices, faces.astype(np.int32))


class AssetStore:
    """Assets under ``root`` (normally ``SHADOWGT_DATA_DIR/assets``: see :meth:`in_data_dir`)."""

    def __init__(self, root: Path | str):
        self.root = Path(root)

    @classmethod
    def in_data_dir(cls, data_dir: Path | str) -> "AssetStore":
        return cls(Path(data_dir) / "assets")

    def folder(self, asset_id: str) -> Path:
        if not is_asset_id(asset_id):
            raise AssetNotFound(asset_id)
        return self.root / asset_id

    def put(self, parsed: ParsedAsset, data: bytes, owner: str = "") -> tuple[AssetInfo, bool]:
        """Store a parsed upload for ``owner``; (its info, True when this owner had not stored it before).

        Raises
        ------
        InsufficientStorage
            The disk is full (``data_dir``: the API's 507); what was half-written is gone.
        StorageError
            Any other failed write.
        """
        info = parsed.info
        d = self.folder(info.id)
        mark = self._mark(info.id, owner)
        fresh = not (d / "info.json").is_file()
        from shadowgt.quota import writing  # redis and RQ: not for the command line's mesh files

        try:
            with writing(f"asset {info.id}"):
                if fresh:
                    d.mkdir(parents=True, exist_ok=True)
                    atomic_write(d / f"data.{info.format}", data)
                    if parsed.vertices is not None:
                        buf = io.BytesIO()
                        np.savez(buf, vertices=parsed.vertices, triangles=parsed.triangles)
                        atomic_write(d / "mesh.npz", buf.getvalue())
                    atomic_write(d / "info.json", json.dumps(asdict(info)).encode())
                new = not mark.exists()
                mark.parent.mkdir(parents=True, exist_ok=True)
                mark.touch()
        except StorageError:
            if fresh:
                shutil.rmtree(d, ignore_errors=True)
            raise
        return info, new

    def add_owner(self, asset_id: str, owner: str) -> tuple[AssetInfo, bool]:
        """``owner`` uploaded bytes already stored (by another key): (the info, True when new for it)."""
        info = self.get(asset_id, None)
        mark = self._mark(asset_id, owner)
        from shadowgt.quota import writing

        with writing(f"asset {asset_id}"):
            new = not mark.exists()
            mark.parent.mkdir(parents=True, exist_ok=True)
            mark.touch()
        return info, new

    def _mark(self, asset_id: str, owner: str) -> Path:
        return self.folder(asset_id) / "owners" / (owner or OPEN_OWNER)

    def stored_bytes(self, asset_id: str) -> int:
        """Bytes the asset's files take (the upload, its parsed mesh, its record)."""
        d = self.folder(asset_id)
        return sum(p.stat().st_size for p in d.iterdir() if p.is_file()) if d.is_dir() else 0

    def owners(self, asset_id: str) -> list[str]:
        d = self.folder(asset_id) / "owners"
        return sorted("" if p.name == OPEN_OWNER else p.name for p in d.iterdir()) if d.is_dir() else []

    def release(self, asset_id: str, owner: str) -> bool:
        """``owner`` no longer keeps the asset; once no owner does, its folder goes. True when it went."""
        self._mark(asset_id, owner).unlink(missing_ok=True)
        if self.owners(asset_id):
            return False
        shutil.rmtree(self.folder(asset_id), ignore_errors=True)
        return True

    def get(self, asset_id: str, owner: str | None = "") -> AssetInfo:
        """The asset's info; ``owner=None`` skips the owner check (the worker, the CLI)."""
        d = self.folder(asset_id)
        try:
            raw = json.loads((d / "info.json").read_text(encoding="utf-8"))
        except (OSError, ValueError):
            raise AssetNotFound(asset_id) from None
        if owner is not None and not (d / "owners" / (owner or OPEN_OWNER)).exists():
            raise AssetNotFound(asset_id)
        return AssetInfo(**raw)

    def data_path(self, asset_id: str, owner: str | None = None) -> Path:
        info = self.get(asset_id, owner)
        return self.folder(asset_id) / f"data.{info.format}"

    def mesh(self, asset_id: str, owner: str | None = None) -> tuple[np.ndarray, np.ndarray]:
        """A mesh asset's (vertices (N, 3) float64 metres, triangles (M, 3) int32)."""
        info = self.get(asset_id, owner)
        if info.kind != "mesh":
            raise AssetError(f"asset {asset_id} is an image, not a mesh", loc=("asset",))
        with np.load(self.folder(asset_id) / "mesh.npz") as z:
            return z["vertices"], z["triangles"]


def referenced_assets(request) -> set[str]:
    """Ids of the assets a :class:`~shadowgt.request.JobRequest` uses: its meshes and textures."""
    from shadowgt.request import Mesh, textured_surfaces

    ids = {obj.asset for obj in request.scene.objects if isinstance(obj, Mesh)}
    ids |= {texture.asset for _, texture in textured_surfaces(request)}
    return {a for a in ids if is_asset_id(a)}


def load_mesh_file(path: Path | str) -> ParsedAsset:
    """A mesh read from a local file (the CLI and Python API accept paths where the API takes ids)."""
    p = Path(path)
    try:
        data = p.read_bytes()
    except OSError as e:
        raise AssetError(f"cannot read {p}: {e.strerror or e}", loc=("asset",)) from None
    parsed = parse_asset(data, p.name)
    if parsed.info.kind != "mesh":
        raise AssetError(f"{p} is an image, not a mesh", loc=("asset",))
    return parsed



def path_mesh_loader(base_dir: Path | str):
    """The hook ``shadowgt render`` and ``shadowgt.render`` validate with: a mesh object's ``asset``
    that is not an id is a file path, relative to ``base_dir`` (the request file's folder).

    Use as ``JobRequest.model_validate(data, context={"mesh_loader": path_mesh_loader(folder)})``;
    the HTTP API never passes it, so it takes ids only.
    """
    base = Path(base_dir)

    def load(path: str) -> tuple[np.ndarray, np.ndarray]:
        parsed = load_mesh_file(base / path)
        return parsed.vertices, parsed.triangles

    return load
