"""Textures (issue 13, item 4): image assets painted on the ground, boxes and prisms, images only.

References: a uniform texture of sRGB value v against ``color`` srgb_to_linear(v) (the same image to
one 8-bit level, the same masks byte for byte); a checkerboard of distinct cells whose colour at
each cell centre, projected into the image with OpenCV's ``cv2.projectPoints``, is the cell's texel
colour lit by the known sun (Lambert, ``SUN_INTENSITY`` and ``SKY_AMBIENT``); deferred images against
direct renders; the 422s of bad references; the scene filter's string literals.
"""

from __future__ import annotations

import io
import json
import math

import cv2
import numpy as np
import pytest
from PIL import Image
from pydantic import ValidationError

import povtemplates
from shadowgt import settings as cfg
from shadowgt.assets import AssetStore, parse_asset
from shadowgt.camera import camera_frame
from shadowgt.errors import SceneRejected
from shadowgt.mask import linear_to_srgb8
from shadowgt.request import JobRequest, format_validation_errors
from shadowgt.pipeline import FrameRenderer, FrameStatus
from shadowgt.povray import PovrayRunner
from shadowgt.scene import batch_scene_text, prepare_scene, Pass
from shadowgt.settings import get_settings
from shadowgt.shading import ImagesMethod
from shadowgt.store import FileKind, FrameStore
from shadowgt.texture import srgb_to_linear
from tests.analytic import sun_vector
from tests.conftest import known_sun_plan, make_request

CAMERA = {"position_m": [3.0, -4.5, 3.2], "look_at_m": [0.0, 0.0, 0.4], "hfov_deg": 60, "width_px": 160,
          "height_px": 120}
# Distinct cells, 4 across and 2 up: a mirrored or turned mapping puts other colours at the centres.
CELLS = np.array([[[230, 40, 40], [40, 200, 60], [50, 60, 220], [230, 220, 50]],
                  [[200, 60, 200], [60, 210, 210], [250, 150, 40], [120, 120, 120]]], dtype=np.uint8)
"""Row 0 is the image's top row."""
CELL_PX = 8
NEAR_CAMERA = {"position_m": [3.0, -3.0, 2.4], "look_at_m": [0.2, 0.1, 0.5], "hfov_deg": 50, "width_px": 160,
               "height_px": 120}
"""Close to the boxes and prisms, seeing their south and east walls and their tops."""


@pytest.fixture()
def store(asset_store) -> AssetStore:
    return asset_store


def put_image(store: AssetStore, pixels: np.ndarray, fmt: str = "PNG") -> str:
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, fmt)
    data = buf.getvalue()
    info, _ = store.put(parse_asset(data, "t." + fmt.lower()), data)
    return info.id


def checker() -> np.ndarray:
    return np.kron(CELLS, np.ones((CELL_PX, CELL_PX, 1), dtype=np.uint8))


def render(request: dict, suns, out_dir, method: str = "direct") -> tuple[FrameRenderer, FrameStore]:
    req = JobRequest.model_validate(request)
    store = FrameStore(out_dir)
    fr = FrameRenderer(req, known_sun_plan(suns), store, images_method=method)
    results = fr.render(range(len(suns)))
    assert all(r.status is FrameStatus.done for r in results), [r.error for r in results]
    return fr, store


def png(store: FrameStore, kind: FileKind, i: int) -> np.ndarray:
    with Image.open(store.frame_path(kind, i)) as im:
        return np.asarray(im).astype(int)


def lit(v8, cos_sun: float) -> np.ndarray:
    """The 8-bit sRGB image value of texel ``v8`` (sRGB) on an unshadowed surface with n · sun = ``cos_sun``."""
    albedo = srgb_to_linear(np.asarray(v8, dtype=float) / 255.0)
    return linear_to_srgb8(albedo * (cfg.SKY_AMBIENT + cfg.SUN_INTENSITY * max(cos_sun, 0.0))).astype(int)


def project(points_enu: np.ndarray, camera: dict = CAMERA) -> np.ndarray:
    """Pixel (column, row) indices of ENU points, by OpenCV (its pixel centres at integers)."""
    cam = camera_frame(JobRequest.model_validate(make_request(camera=camera)).camera)
    R = np.stack([cam.right, -cam.up, cam.forward])
    rvec, _ = cv2.Rodrigues(R)
    k = np.array([[cam.fx, 0.0, cam.cx - 0.5], [0.0, cam.fy, cam.cy - 0.5], [0.0, 0.0, 1.0]])
    uv, _ = cv2.projectPoints(np.asarray(points_enu, float), rvec, -R @ cam.position, k, np.zeros(5))
    return uv.reshape(-1, 2)


def sample_cells(image: np.ndarray, centres: np.ndarray, axes: tuple[np.ndarray, np.ndarray], reach_m: float,
                 camera: dict = CAMERA):
    """(pixel value, index) at each projected cell centre whose pixel lies well inside its cell: the centre
    moved ``reach_m`` along either in-surface axis projects at least 1.5 px away (so the pixel's
    footprint stays within that reach)."""
    out = []
    uv = project(centres, camera)
    for k, (c, p) in enumerate(zip(centres, uv)):
        ends = project(np.array([c + s * reach_m * a for a in axes for s in (-1, 1)]), camera)
        if np.min(np.linalg.norm(ends - p, axis=1)) < 1.5:
            continue
        col, row = int(round(p[0])), int(round(p[1]))
        if 1 <= col < image.shape[1] - 1 and 1 <= row < image.shape[0] - 1:
            out.append((image[row, col], k))
    return out


# --- uniform textures are the colour ---------------------------------------------------------------

def uniform_scene(store, textured: bool, *, dark=False) -> dict:
    values = {"ground": [150, 140, 120], "box": [90, 120, 200], "prism": [200, 180, 60]}
    if dark:
        values["box"] = [40, 50, 70]

    def paint(name, size):
        v = values[name]
        if textured:
            return {"texture": {"asset": put_image(store, np.full((6, 5, 3), v, np.uint8)), "size_m": size}}
        return {"color": srgb_to_linear(np.array(v) / 255.0).tolist()}

    objects = [
        {"type": "box", "center_m": [0.0, 0.0, 0.5], "size_m": [1.0, 0.8, 1.0], "yaw_deg": 25.0, **paint("box", [0.3, 0.4])},
        {"type": "prism", "footprint_m": [[1.0, 0.8], [1.8, 0.9], [1.6, 1.7], [1.1, 1.5]], "height_m": 0.7,
         **paint("prism", [0.5, 0.5])},
    ]
    req = make_request(camera=CAMERA, scene={"ground": paint("ground", [0.7, 0.9]), "objects": objects},
                       output={"mask_method": "exact", "images": True})
    return req


SUNS = [(120.0, 35.0), (230.0, 12.0)]


def test_a_uniform_texture_gives_the_images_and_masks_of_its_colour(tmp_path, store):
    for method in ("direct", "deferred"):
        fr_c, colour = render(uniform_scene(store, False), SUNS, tmp_path / f"c-{method}", method)
        fr_t, textured = render(uniform_scene(store, True), SUNS, tmp_path / f"t-{method}", method)
        assert fr_t.images_method is ImagesMethod(method)
        for i in range(len(SUNS)):
            for kind in (FileKind.image, FileKind.shadowless):
                diff = np.abs(png(colour, kind, i) - png(textured, kind, i))
                assert diff.max() <= 1, (method, kind, i, diff.max(), (diff > 1).sum())
            assert colour.frame_path(FileKind.mask, i).read_bytes() == textured.frame_path(FileKind.mask, i).read_bytes()
            assert png(colour, FileKind.mask, i).any()


# --- checkerboards: orientation and scale ------------------------------------------------------------

def cell_colour(u_m: float, v_m: float, size_m) -> np.ndarray:
    """The texel colour at (u, v) metres of a surface's texture coordinates (tile ``size_m``, repeated)."""
    fu, fv = (u_m / size_m[0]) % 1.0, (v_m / size_m[1]) % 1.0
    col = int(fu * CELLS.shape[1])
    row = CELLS.shape[0] - 1 - int(fv * CELLS.shape[0])
    return CELLS[row, col]


def test_checkerboard_ground_in_plan_view(tmp_path, store):
    """Image left-right along east, bottom-up along north, one tile ``size_m``, tiles from the ENU origin."""
    size = [2.0, 0.8]  # cells of 0.5 m east by 0.4 m north
    tex = put_image(store, checker())
    req = make_request(camera=CAMERA, scene={"ground": {"texture": {"asset": tex, "size_m": size}}, "objects": []},
                       output={"mask_method": "exact", "images": True})
    sun = (160.0, 50.0)
    _, frames = render(req, [sun], tmp_path)
    image = png(frames, FileKind.shadowless, 0)
    xs = np.arange(-6.0, 6.0, 0.5) + 0.25
    ys = np.arange(-4.0, 8.0, 0.4) + 0.2
    centres = np.array([[x, y, 0.0] for x in xs for y in ys])
    samples = sample_cells(image, centres, (np.array([1.0, 0, 0]), np.array([0, 1.0, 0])), 0.12)
    assert len(samples) >= 40, len(samples)
    cos_sun = float(sun_vector(*sun)[2])
    for value, k in samples:
        want = lit(cell_colour(centres[k][0], centres[k][1], size), cos_sun)
        assert np.abs(value - want).max() <= 1, (centres[k], value, want)


def test_checkerboard_on_box_faces(tmp_path, store):
    """Walls: u left to right seen from outside from the wall's bottom-left corner, v up from the base;
    the top in plan view from its south-west corner; all in the box's own axes (yaw turns them)."""
    size = [0.8, 0.6]  # cells of 0.2 m by 0.3 m
    tex = put_image(store, checker())
    # Half the height is 1.5 cells and half the width 3.75: a tile grid from the centre would show other cells.
    centre, dims = np.array([0.2, 0.1, 0.45]), np.array([1.5, 1.1, 0.9])
    sun = (135.0, 30.0)
    s = sun_vector(*sun)
    for yaw in (0.0, -20.0):
        box = {"type": "box", "center_m": centre.tolist(), "size_m": dims.tolist(), "yaw_deg": yaw,
               "texture": {"asset": tex, "size_m": size}}
        req = make_request(camera=NEAR_CAMERA, scene={"objects": [box]}, output={"mask_method": "exact", "images": True})
        _, frames = render(req, [sun], tmp_path / str(yaw))
        image = png(frames, FileKind.image, 0)
        c, w = math.cos(math.radians(yaw)), math.sin(math.radians(yaw))
        east, north, up = np.array([c, w, 0.0]), np.array([-w, c, 0.0]), np.array([0.0, 0.0, 1.0])
        half = dims / 2
        base = centre - half[2] * up
        # (outward normal, the face's bottom-left corner seen from outside, u direction, its width along u)
        faces = {"south": (-north, base - half[0] * east - half[1] * north, east, dims[0]),
                 "east": (east, base + half[0] * east - half[1] * north, north, dims[1])}
        checked = 0
        for name, (normal, corner, u_dir, width) in faces.items():
            us, vs = np.arange(0.1, width, 0.2), np.arange(0.15, dims[2], 0.3)
            pts = np.array([corner + u * u_dir + v * up for u in us for v in vs])
            got = sample_cells(image, pts, (u_dir, up), 0.07, NEAR_CAMERA)
            assert len(got) >= 6, (yaw, name, len(got))
            for value, k in got:
                u, v = us[k // len(vs)], vs[k % len(vs)]
                want = lit(cell_colour(u, v, size), float(normal @ s))
                assert np.abs(value - want).max() <= 1, (yaw, name, u, v, value, want)
            checked += len(got)
        # The top, from its south-west corner.
        sw = centre + half[2] * up - half[0] * east - half[1] * north
        us, vs = np.arange(0.1, dims[0], 0.2), np.arange(0.15, dims[1], 0.3)
        pts = np.array([sw + u * east + v * north for u in us for v in vs])
        got = sample_cells(image, pts, (east, north), 0.07, NEAR_CAMERA)
        assert len(got) >= 6, (yaw, "top", len(got))
        for value, k in got:
            u, v = us[k // len(vs)], vs[k % len(vs)]
            want = lit(cell_colour(u, v, size), float(s[2]))
            assert np.abs(value - want).max() <= 1, (yaw, "top", u, v, value, want)


def test_checkerboard_on_prism_walls(tmp_path, store):
    """A wall's u is p · right (right: the outward normal turned 90° counter-clockwise), from the ENU origin;
    v up from base_z_m; the top in plan view like the ground."""
    size = [0.8, 0.6]
    tex = put_image(store, checker())
    base_z = 0.0
    # A south wall along y = -0.5 and a wall facing south-east.
    footprint = [[-1.0, -0.5], [0.6, -0.5], [1.4, 0.3], [1.4, 1.2], [-1.0, 1.2]]
    sun = (150.0, 35.0)
    s = sun_vector(*sun)
    prism = {"type": "prism", "footprint_m": footprint, "height_m": 1.2, "texture": {"asset": tex, "size_m": size}}
    req = make_request(camera=NEAR_CAMERA, scene={"objects": [prism]}, output={"mask_method": "exact", "images": True})
    _, frames = render(req, [sun], tmp_path)
    image = png(frames, FileKind.image, 0)
    up = np.array([0.0, 0.0, 1.0])
    for a, b in ((footprint[0], footprint[1]), (footprint[1], footprint[2])):
        a, b = np.array(a + [base_z]), np.array(b + [base_z])
        t = (b - a) / np.linalg.norm(b - a)
        normal = np.array([t[1], -t[0], 0.0])  # the shell is counter-clockwise: outward is to the right
        right = np.array([-normal[1], normal[0], 0.0])
        length = float(np.linalg.norm(b - a))
        pts = np.array([a + d * t + v * up for d in np.arange(0.05, length, 0.1) for v in np.arange(0.15, 1.2, 0.3)])
        got = sample_cells(image, pts, (t, up), 0.07, NEAR_CAMERA)
        checked = 0
        for value, k in got:
            p = pts[k]
            want = lit(cell_colour(float(p @ right), p[2] - base_z, size), float(normal @ s))
            # Cells 0.2 m wide: keep only centres well inside theirs along u (the wall need not start on a tile edge).
            fu = (float(p @ right) / size[0] * CELLS.shape[1]) % 1.0
            if 0.25 < fu < 0.75:
                assert np.abs(value - want).max() <= 1, (t, p, value, want)
                checked += 1
        assert checked >= 4, (t, checked)


# --- masks never change ------------------------------------------------------------------------------

@pytest.mark.parametrize("method", ["exact", "difference"])
def test_masks_are_unchanged_byte_for_byte(tmp_path, store, method):
    """A checkerboard against the colour of its darkest cell (the difference method's threshold follows
    the darkest texel, so both requests get the same threshold)."""
    tex = put_image(store, checker())
    darkest = CELLS.reshape(-1, 3)[np.argmin(CELLS.reshape(-1, 3).max(axis=1))]
    colour = srgb_to_linear(darkest / 255.0).tolist()
    suns = [(120.0, 35.0), (230.0, 15.0), (10.0, 60.0)]

    def scene(textured: bool) -> dict:
        paint = {"texture": {"asset": tex, "size_m": [0.9, 0.7]}} if textured else {"color": colour}
        objects = [{"type": "box", "center_m": [0.0, 0.0, 0.5], "size_m": [1.0, 0.8, 1.0], "yaw_deg": 25.0, **paint},
                   {"type": "prism", "footprint_m": [[1.0, 0.8], [1.8, 0.9], [1.6, 1.7], [1.1, 1.5]], "height_m": 0.7,
                    **paint}]
        return make_request(camera=CAMERA, scene={"ground": paint, "objects": objects},
                            output={"mask_method": method, "images": True,
                                    "attached_shadow_mask": method == "exact"})

    _, plain = render(scene(False), suns, tmp_path / "plain")
    _, textured = render(scene(True), suns, tmp_path / "textured")
    for i in range(len(suns)):
        a = plain.frame_path(FileKind.mask, i).read_bytes()
        assert a == textured.frame_path(FileKind.mask, i).read_bytes(), (method, i)
        assert png(plain, FileKind.mask, i).any()
    if method == "exact":
        for i in range(len(suns)):
            assert (plain.root / "attached" / f"{i:06d}.png").read_bytes() == \
                (textured.root / "attached" / f"{i:06d}.png").read_bytes()


def test_deferred_images_with_textures_equal_direct_ones(tmp_path, store):
    tex = put_image(store, checker())
    objects = [{"type": "box", "center_m": [0.0, 0.0, 0.5], "size_m": [1.0, 0.8, 1.0], "yaw_deg": 25.0,
                "texture": {"asset": tex, "size_m": [0.5, 0.5]}},
               {"type": "prism", "footprint_m": [[1.0, 0.8], [1.8, 0.9], [1.6, 1.7], [1.1, 1.5]], "height_m": 0.7,
                "texture": {"asset": tex, "size_m": [0.4, 0.6]}},
               {"type": "cylinder", "base_m": [-1.2, 0.8, 0], "radius_m": 0.2, "height_m": 0.9}]
    req = make_request(camera=CAMERA, scene={"ground": {"texture": {"asset": tex, "size_m": [1.5, 1.1]}},
                                             "objects": objects},
                       output={"mask_method": "exact", "images": True})
    suns = [(120.0, 35.0), (230.0, 8.0), (10.0, 80.0)]
    _, direct = render(req, suns, tmp_path / "direct", "direct")
    fr, deferred = render(req, suns, tmp_path / "deferred", "deferred")
    assert fr.images_method is ImagesMethod.deferred, fr.images_direct_reason
    for i in range(len(suns)):
        for kind in (FileKind.image, FileKind.shadowless):
            diff = np.abs(png(direct, kind, i) - png(deferred, kind, i))
            assert diff.max() <= 1, (kind, i, diff.max(), (diff > 1).sum())


def test_darkest_texel_sets_the_difference_threshold(store):
    from shadowgt.truth.cast import darkest_albedo

    tex = put_image(store, checker())
    req = JobRequest.model_validate(make_request(scene={"ground": {"texture": {"asset": tex, "size_m": [1, 1]}},
                                                        "objects": []}))
    darkest = CELLS.reshape(-1, 3).max(axis=1).min()
    assert darkest_albedo(req) == pytest.approx(float(srgb_to_linear(darkest / 255.0)))


def test_alpha_palette_and_jpeg_textures_are_opaque_rgb(store):
    """What POV-Ray reads is an 8-bit RGB PNG: alpha dropped (it would make the surface see-through),
    palette and JPEG decoded by Pillow."""
    from shadowgt.texture import load

    rgba = np.dstack([checker(), np.full(checker().shape[:2], 10, np.uint8)])
    for pixels, fmt, mode in ((rgba, "PNG", None), (checker(), "PNG", "P"), (checker(), "JPEG", None)):
        buf = io.BytesIO()
        im = Image.fromarray(pixels)
        (im.convert(mode, palette=Image.Palette.ADAPTIVE) if mode else im).save(buf, fmt)
        data = buf.getvalue()
        info, _ = store.put(parse_asset(data, "t." + fmt.lower()), data)
        with Image.open(io.BytesIO(load(info.id).png)) as out:
            assert out.format == "PNG" and out.mode == "RGB" and "gamma" not in out.info and "icc_profile" not in out.info
            got = np.asarray(out).astype(int)
        if fmt == "JPEG":  # lossy: the decoded pixels, exactly
            with Image.open(io.BytesIO(data)) as jpeg:
                assert np.array_equal(got, np.asarray(jpeg.convert("RGB")))
        else:
            assert np.array_equal(got, checker())


# --- validation ----------------------------------------------------------------------------------------

def _errors(req, **kw) -> list[str]:
    with pytest.raises(ValidationError) as e:
        JobRequest.model_validate(req, **kw)
    return format_validation_errors(e.value)


A = "a" * 64


@pytest.mark.parametrize("where", ["ground", "box", "prism"])
@pytest.mark.parametrize("texture, reason", [
    ({"asset": A, "size_m": [1.0, 0.0]}, "greater than or equal"),
    ({"asset": A, "size_m": [-1.0, 1.0]}, "greater than or equal"),
    ({"asset": A, "size_m": [1.0, 1e9]}, "less than or equal"),
    ({"asset": A, "size_m": [float("nan"), 1.0]}, "finite"),
    ({"asset": A, "size_m": [float("inf"), 1.0]}, "finite"),
    ({"asset": A, "size_m": [1.0]}, "at least 2"),
    ({"asset": A, "size_m": [True, 1.0]}, ""),
    ({"asset": "../../etc/passwd", "size_m": [1.0, 1.0]}, "should match pattern"),
    ({"asset": A.upper(), "size_m": [1.0, 1.0]}, "should match pattern"),
    ({"asset": A, "size_m": [1.0, 1.0], "file": "x.png"}, "Extra inputs"),
])
def test_bad_textures_name_the_field(where, texture, reason):
    if where == "ground":
        scene, prefix = {"ground": {"texture": texture}}, "scene.ground.texture"
    elif where == "box":
        scene = {"objects": [{"type": "box", "center_m": [0, 0, 0.5], "size_m": [1, 1, 1], "texture": texture}]}
        prefix = "scene.objects.0.box.texture"
    else:
        scene = {"objects": [{"type": "prism", "footprint_m": [[0, 0], [1, 0], [0, 1]], "height_m": 1,
                              "texture": texture}]}
        prefix = "scene.objects.0.prism.texture"
    lines = _errors(make_request(scene=scene))
    assert lines and all(line.startswith(prefix) for line in lines), lines
    assert reason in lines[0], lines


def test_color_and_texture_together_are_refused():
    t = {"asset": A, "size_m": [1.0, 1.0]}
    lines = _errors(make_request(scene={"ground": {"color": [0.5, 0.5, 0.5], "texture": t}}))
    assert lines == ["scene.ground.texture: give color or texture, not both"]
    box = {"type": "box", "center_m": [0, 0, 0.5], "size_m": [1, 1, 1], "color": [0.5, 0.5, 0.5], "texture": t}
    lines = _errors(make_request(scene={"objects": [box]}))
    assert lines == ["scene.objects.0.box.texture: give color or texture, not both"]
    # Other objects take no texture.
    cyl = {"type": "cylinder", "base_m": [0, 0, 0], "radius_m": 1, "height_m": 1, "texture": t}
    assert _errors(make_request(scene={"objects": [cyl]}))[0].startswith("scene.objects.0.cylinder.texture")
    # Neither: today's default colour.
    req = JobRequest.model_validate(make_request(scene={"objects": [{k: v for k, v in box.items()
                                                                    if k not in ("color", "texture")}]}))
    assert req.scene.objects[0].texture is None and req.scene.objects[0].color == [0.7, 0.7, 0.7]


def test_a_textured_request_survives_its_own_round_trip():
    """The API stores ``model_dump(mode="json")`` and workers validate it again: no colour is written
    beside a texture (the default one is filled in)."""
    t = {"asset": A, "size_m": [1.0, 2.0]}
    req = JobRequest.model_validate(make_request(scene={"ground": {"texture": t}, "objects": [
        {"type": "box", "center_m": [0, 0, 0.5], "size_m": [1, 1, 1], "texture": t},
        {"type": "prism", "footprint_m": [[0, 0], [1, 0], [0, 1]], "height_m": 1, "texture": t},
        {"type": "box", "center_m": [3, 0, 0.5], "size_m": [1, 1, 1], "color": [0.1, 0.2, 0.3]}]}))
    dumped = req.model_dump(mode="json")
    assert "color" not in dumped["scene"]["ground"] and "color" not in dumped["scene"]["objects"][0]
    assert "color" not in dumped["scene"]["objects"][1] and dumped["scene"]["objects"][2]["color"] == [0.1, 0.2, 0.3]
    again = JobRequest.model_validate(json.loads(json.dumps(dumped)))
    assert again.scene.ground.texture.size_m == [1.0, 2.0] and again.model_dump(mode="json") == dumped


def test_too_many_distinct_textures_are_refused():
    objects = [{"type": "box", "center_m": [2.0 * k, 0, 0.5], "size_m": [1, 1, 1],
                "texture": {"asset": f"{k:064x}", "size_m": [1, 1]}} for k in range(cfg.MAX_TEXTURES_PER_SCENE + 1)]
    lines = _errors(make_request(scene={"objects": objects}))
    assert lines[0].startswith(f"scene.objects.{cfg.MAX_TEXTURES_PER_SCENE}.texture.asset: a scene may use at most")
    # The same image on every object is one texture.
    for o in objects:
        o["texture"]["asset"] = A
    JobRequest.model_validate(make_request(scene={"objects": objects}))


def test_api_checks_texture_assets_for_the_caller(redis_server, tmp_path):
    from tests.test_assets import BOX_OBJ, client, png_bytes, upload

    c = client(redis_server, tmp_path, SHADOWGT_API_KEYS="key-a,key-b")
    a, b = {"X-API-Key": "key-a"}, {"X-API-Key": "key-b"}
    image = upload(c, png_bytes(), "t.png", **a).json()["id"]
    mesh = upload(c, BOX_OBJ, "box.obj", **a).json()["id"]

    def req(ground_asset, box_asset=image):
        return make_request(scene={"ground": {"texture": {"asset": ground_asset, "size_m": [1, 1]}},
                                   "objects": [{"type": "box", "center_m": [0, 0, 0.5], "size_m": [1, 1, 1],
                                                "texture": {"asset": box_asset, "size_m": [1, 1]}}]})

    assert c.post("/v1/jobs", json=req(image), headers=a).status_code == 202
    ground_loc = ["body", "scene", "ground", "texture", "asset"]
    for body, headers, loc, words in (
        (req("f" * 64), a, ground_loc, "no such asset"),
        (req(mesh), a, ground_loc, "is a mesh, not an image"),
        (req(image), b, ground_loc, "no such asset"),
        (req(image, mesh), a, ["body", "scene", "objects", 0, "texture", "asset"], "is a mesh, not an image"),
    ):
        r = c.post("/v1/jobs", json=body, headers=headers)
        assert r.status_code == 422, r.text
        assert r.json()["detail"][0]["loc"] == loc and words in r.json()["detail"][0]["msg"], r.json()
    r = c.post("/v1/previews", json={"request": req(image), "frame_index": 0}, headers=b)
    assert r.status_code == 422 and r.json()["detail"][0]["loc"] == ["body", "request", *ground_loc[1:]], r.text
    # Bad numbers are 422s naming the field, never 5xx.
    for size in ("[1e309, 1]", "[NaN, 1]", "[0, 1]", '["a", 1]', "[1, 1, 1]", "1"):
        body = json.dumps(req(image)).replace('"size_m": [1, 1]}', '"size_m": ' + size + "}", 1)
        r = c.post("/v1/jobs", content=body, headers={**a, "Content-Type": "application/json"})
        assert r.status_code == 422, (size, r.status_code, r.text)
        assert r.json()["detail"][0]["loc"][:5] == ["body", "scene", "ground", "texture", "size_m"], (size, r.text)
    schema = c.get("/openapi.json").json()
    assert "Texture" in schema["components"]["schemas"], sorted(schema["components"]["schemas"])


# --- the scene filter -------------------------------------------------------------------------------------

def test_the_filter_accepts_only_the_generated_file_names(store):
    tex = put_image(store, checker())
    req = JobRequest.model_validate(make_request(scene={"ground": {"texture": {"asset": tex, "size_m": [1, 1]}}}))
    scene = prepare_scene(req)
    assert list(scene.files) == ["tex0.png"]
    text = batch_scene_text(scene, np.array([[0.0, 0.0, 1.0]]), [Pass.image])
    assert 'png "tex0.png"' in text
    assert povtemplates.foreign_words(text, frozenset(scene.files)) == []
    # Without the file given, the literal is refused; so is any other literal, with or without png.
    assert '"' in povtemplates.foreign_words(text)
    for extra in ('#declare Y = "tex0.png";', 'png "tex1.png"', 'png "/etc/passwd"', 'png "tex0.png" "x"',
                  '#fopen F "tex0.png" write'):
        assert povtemplates.foreign_words(text + "\n" + extra, frozenset(scene.files)) != [], extra
    runner = PovrayRunner()
    with pytest.raises(SceneRejected):
        runner.render_batch(text + '\n#declare Y = "tex0.png";', 1, 8, 6, extra_files=scene.files)
    with pytest.raises(SceneRejected):
        runner.render_batch(text.replace("tex0.png", "../x.png"), 1, 8, 6, extra_files={"../x.png": b""})
    # The real thing renders.
    [img] = runner.render_batch(text, 1, 8, 6, extra_files=scene.files)
    assert img.shape == (6, 8, 3)


# --- end to end: the API takes the upload, a real worker renders it ------------------------------------

def test_a_textured_job_through_the_api_and_a_worker(stack, monkeypatch):
    from tests.stack import wait_for
    from tests.test_assets import upload

    client, worker, data, tmp = stack
    r = upload(client, _png(checker()), "checker.png")
    assert r.status_code == 201, r.text
    tex = r.json()["id"]
    req = make_request(camera=NEAR_CAMERA, time={"start": "2012-06-23T15:00:00", "end": "2012-06-23T15:10:00",
                                                 "step_s": 600},
                       scene={"ground": {"texture": {"asset": tex, "size_m": [1.2, 0.9]}},
                              "objects": [{"type": "box", "center_m": [0.2, 0.1, 0.45], "size_m": [1.5, 1.1, 0.9],
                                           "texture": {"asset": tex, "size_m": [0.8, 0.6]}}]},
                       output={"mask_method": "exact", "images": True})
    job = client.post("/v1/jobs", json=req)
    assert job.status_code == 202, job.text
    url = job.json()["status_url"]
    worker()
    final = wait_for(lambda: (s := client.get(url).json())["status"] == "finished" and s, 120, what="the job")
    assert final["frames_done"] == 2 and final["frames_failed"] == 0, final
    # The same request rendered here, from the same store, is what the worker made.
    monkeypatch.setenv("SHADOWGT_DATA_DIR", str(data))
    get_settings.cache_clear()
    try:
        _, local = render(req, [(f["sun_azimuth_deg"], f["sun_apparent_elevation_deg"])
                                for f in client.get(f"{url}/frames").json()], tmp / "local", "deferred")
    finally:
        get_settings.cache_clear()
    for f in client.get(f"{url}/frames").json():
        with Image.open(io.BytesIO(client.get(f["image_url"]).content)) as im:
            remote = np.asarray(im).astype(int)
        assert np.abs(remote - png(local, FileKind.image, f["index"])).max() <= 1
        assert client.get(f["mask_url"]).content == local.frame_path(FileKind.mask, f["index"]).read_bytes()
        # Textured: the checker's cells, not one colour.
        assert len(np.unique(remote.reshape(-1, 3), axis=0)) > 20


def _png(pixels: np.ndarray) -> bytes:
    buf = io.BytesIO()
    Image.fromarray(pixels).save(buf, "PNG")
    return buf.getvalue()
