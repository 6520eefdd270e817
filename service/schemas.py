"""The API's response models (the request model is ``shadowgt.request.JobRequest``)."""

from __future__ import annotations

from datetime import datetime

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter, field_validator, model_validator

from shadowgt.request import (EXAMPLE_REQUEST, Count, Distortion, Intrinsics, IsoDatetime, JobRequest, Location, Number,
                             TimeForm, TimeRange, check_time)
from shadowgt.settings import MAX_IMAGE_SIDE_PX, POSE_MAX_POINTS
from shadowgt.queue import JobStatus
from shadowgt.pipeline import FrameStatus

JobCreate = JobRequest
"""What ``POST /v1/jobs`` takes: the contract's job request."""

EXAMPLE_ID = "3f0c7d1e9a2b4c5d8e7f6a5b4c3d2e1f"


class JobAccepted(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{"id": EXAMPLE_ID, "status_url": f"/v1/jobs/{EXAMPLE_ID}"}]})
    id: str
    status_url: str
    warnings: list["WarningItem"] = Field(default_factory=list, description="accepted, but probably not meant (loc, msg)")


class JobSummary(BaseModel):
    id: str
    status: JobStatus
    frames_total: int
    frames_done: int
    frames_failed: int
    created_at: str
    finished_at: str | None


class JobPublic(JobSummary):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": EXAMPLE_ID, "status": "running", "frames_total": 301, "frames_done": 120, "frames_failed": 0,
        "created_at": "2026-12-12T08:00:00.000Z", "finished_at": None, "error": None, "request": EXAMPLE_REQUEST}]})
    error: str | None
    request: dict
    warnings: list["WarningItem"] = Field(default_factory=list, description="kept from submission: e.g. a time zone "
                                                                             "that does not match the coordinates")
    chunks_total: int | None = Field(default=None, description="chunks the job is cut into (RQ jobs of chunk_frames frames)")
    chunks_queued: int | None = Field(default=None, description="chunks on the render queue, waiting for a worker")
    chunks_running: int | None = Field(default=None, description="chunks a worker is rendering now")
    chunks_ended: int | None = Field(default=None, description="chunks done (rendered, failed or skipped)")
    chunk_frames: int | None = Field(default=None, description="frames a chunk holds (the last may hold fewer)")
    started_at: str | None = Field(default=None, description="when a worker began the job's first chunk (null before)")


class FramePublic(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "index": 0, "time_utc": "2012-06-23T20:00:00Z", "time_local": "2012-06-23T15:00:00-05:00",
        "sun_azimuth_deg": 282.643527, "sun_elevation_deg": 72.136777, "sun_apparent_elevation_deg": 72.141101,
        "shadow_pixels": 1462, "status": "done", "mask_url": f"/v1/jobs/{EXAMPLE_ID}/frames/0/mask.png",
        "image_url": f"/v1/jobs/{EXAMPLE_ID}/frames/0/image.png",
        "shadowless_url": f"/v1/jobs/{EXAMPLE_ID}/frames/0/shadowless.png"}]})
    index: int
    time_utc: str
    time_local: str
    sun_azimuth_deg: float
    sun_elevation_deg: float
    sun_apparent_elevation_deg: float
    shadow_pixels: int
    status: FrameStatus
    mask_url: str | None
    image_url: str | None
    shadowless_url: str | None
    error: str = ""
    magnetic_declination_deg: float = 0.0
    sun_azimuth_scene_deg: float
    reused_from: int | None = Field(default=None, description="the rendered frame whose files this one reuses")
    dni_w_m2: float | None = Field(default=None, description="clear-sky direct normal irradiance (Ineichen), W/m²")
    dhi_w_m2: float | None = Field(default=None, description="clear-sky diffuse horizontal irradiance, W/m²")
    ghi_w_m2: float | None = Field(default=None, description="clear-sky global horizontal irradiance, W/m²")
    footage_frame: int | None = Field(default=None, description="a footage-timed job: the frame's number in its "
                                                                "footage (0-based, presentation order)")
    footage_time_utc: str | None = Field(default=None, description="a footage-timed job: that footage frame's "
                                                                   "instant on the footage's own clock (time_utc "
                                                                   "is it + clock_offset_s)")


_INSTANT = TypeAdapter(IsoDatetime)
_TIME_FORM = TypeAdapter(TimeForm)


class SunRequest(BaseModel):
    """``POST /v1/sun``: a location and a time: one instant, or any form of a job's ``time``."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [
        {"location": EXAMPLE_REQUEST["location"], "time": "2012-06-23T15:00:00"},
        {"location": EXAMPLE_REQUEST["location"],
         "time": {"start": "2012-06-23T15:00:00", "end": "2012-06-23T20:00:00", "step_s": 3600}},
        {"location": EXAMPLE_REQUEST["location"],
         "time": {"instants": ["2012-06-23T15:00:03.250-05:00", "2012-06-23T16:42:00-05:00"], "clock_offset_s": 2.5}}]})
    location: Location
    time: IsoDatetime | TimeForm = Field(description="an ISO 8601 instant, or a job's time: {start, end, step_s} "
                                                     "(a range), {instants} (a list) or {footage} (a footage id); "
                                                     "each with clock_offset_s, daily_window, skip_night")

    @field_validator("time", mode="wrap")
    @classmethod
    def _instant_or_form(cls, value, handler):
        # One branch by the input's shape, so an error names time.step_s, not pydantic's union
        # members (``time.TimeRange.step_s`` beside a "not a datetime" for the same input).
        if isinstance(value, dict):
            return _TIME_FORM.validate_python(value)
        if not isinstance(value, (str, int, float)) or isinstance(value, bool):
            raise ValueError("must be an ISO 8601 date and time or a JSON object")
        return _INSTANT.validate_python(value)

    @model_validator(mode="after")
    def _check(self) -> "SunRequest":
        check_time(self.location, self.time_form)
        return self

    @property
    def time_form(self):
        """The time as a form of a job's ``time`` (one instant is a range of one frame)."""
        if not isinstance(self.time, datetime):
            return self.time
        return TimeRange(start=self.time, end=self.time, step_s=1.0)


class SunFrame(BaseModel):
    index: int
    time_utc: str
    time_local: str
    sun_azimuth_deg: float
    sun_elevation_deg: float
    sun_apparent_elevation_deg: float
    magnetic_declination_deg: float
    sun_azimuth_scene_deg: float
    dni_w_m2: float | None = Field(default=None, description="clear-sky direct normal irradiance (Ineichen), W/m²")
    dhi_w_m2: float | None = Field(default=None, description="clear-sky diffuse horizontal irradiance, W/m²")
    ghi_w_m2: float | None = Field(default=None, description="clear-sky global horizontal irradiance, W/m²")
    footage_frame: int | None = Field(default=None, description="a footage-timed time: the frame's number in the "
                                                                "footage")
    footage_time_utc: str | None = Field(default=None, description="a footage-timed time: that frame's instant on "
                                                                   "the footage's own clock (time_utc is it + "
                                                                   "clock_offset_s)")


class Health(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{"status": "ok", "redis": True, "povray": True,
                                                               "povray_version": "3.7.0.10"}]})
    status: str
    redis: bool
    povray: bool
    povray_version: str | None = None
    detail: str | None = None
    sandbox: str | None = Field(default=None, description="SHADOWGT_SANDBOX as this API sees it: bwrap or off")
    workers_by_sandbox: dict[str, int] | None = Field(
        default=None, description="live workers by how they confine POV-Ray, e.g. {\"bwrap\": 2, \"off\": 0}")
    warnings: list[str] = Field(default_factory=list, description="e.g. workers running POV-Ray without a sandbox")
    api_keys: bool = Field(default=False, description="whether /v1 calls need an API key (SHADOWGT_API_KEYS is set)")


BAD_BODY = {400: {"description": "the body could not be read as JSON (bytes that are not UTF-8, say)"}}


class ErrorBody(BaseModel):
    detail: str | list


class PreviewAccepted(BaseModel):
    id: str
    status_url: str
    warnings: list["WarningItem"] = Field(default_factory=list)


class PreviewCreate(BaseModel):
    """``POST /v1/previews``: a job request and the planned frame to render now."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [{"request": EXAMPLE_REQUEST, "frame_index": 0}]})
    request: JobRequest
    frame_index: Count = Field(default=0, description="index into the request's planned frames (0 = the first)")
    backdrop: str | None = Field(default=None, description="an image asset's id (POST /v1/assets), the camera's size: "
                                                           "the answer then has backdrop_overlay_url")


class PreviewPublic(BaseModel):
    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": EXAMPLE_ID, "status": "finished", "error": None, "render_s": 1.1, "width_px": 512, "height_px": 384,
        "frame": {"index": 0, "time_utc": "2012-06-23T20:00:00Z", "time_local": "2012-06-23T15:00:00-05:00",
                  "sun_azimuth_deg": 282.643527, "sun_elevation_deg": 72.136777,
                  "sun_apparent_elevation_deg": 72.141101, "magnetic_declination_deg": 0.0,
                  "sun_azimuth_scene_deg": 282.643527, "shadow_pixels": 1462},
        "image_url": f"/v1/previews/{EXAMPLE_ID}/image.png", "mask_url": f"/v1/previews/{EXAMPLE_ID}/mask.png",
        "overlay_url": f"/v1/previews/{EXAMPLE_ID}/overlay.png"}]})
    id: str
    status: str = Field(description="queued | running | finished | failed")
    error: str | None
    frame: dict = Field(description="the frame-table row of the chosen frame (time and sun); shadow_pixels once rendered")
    render_s: float | None = Field(description="seconds the worker took to render the preview frame")
    width_px: int = Field(description="the preview's image size (the request's aspect, at most 512 px a side)")
    height_px: int
    image_url: str | None
    mask_url: str | None
    overlay_url: str | None
    backdrop_overlay_url: str | None = Field(default=None, description="with a backdrop: the real frame with the cast "
                                                                       "shadows tinted and the objects outlined")
    warnings: list["WarningItem"] = Field(default_factory=list)


class EstimateRates(BaseModel):
    """What the lab form uses to estimate how long a job takes (an estimate, not a promise)."""

    frame_overhead_s: float = Field(description="seconds a frame costs whatever its size (one worker)")
    s_per_megapixel: float = Field(description="seconds a frame costs per million pixels (one worker)")
    preview_startup_s: float = Field(description="extra seconds a one-frame preview costs (POV-Ray start, imports)")
    workers: int = Field(description="RQ workers registered now")
    render_processes: int = Field(default=1, description="POV-Ray processes a worker spreads a chunk over "
                                                         "(SHADOWGT_RENDER_PROCESSES as the API sees it)")


# --- calibrated cameras, evaluation, export -------------------------------------------


class FrameWithAttached(FramePublic):
    """A frame-table entry with the self-shadow mask's URL (``output.attached_shadow_mask``)."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        **FramePublic.model_config["json_schema_extra"]["examples"][0],
        "attached_url": f"/v1/jobs/{EXAMPLE_ID}/frames/0/attached.png"}]})
    attached_url: str | None = Field(default=None, description="the self (attached) shadow mask, when the job asked for it")
    penumbra_url: str | None = Field(default=None, description="the penumbra (255 × the share of the solar disc hidden), "
                                                               "when the job asked for output.penumbra")
    footage_url: str | None = Field(default=None, description="a job timed by footage: the footage frame (JPEG)")
    footage_overlay_url: str | None = Field(default=None, description="a job timed by footage: the footage frame "
                                                                      "with the cast shadows over it")


class IntrinsicsOut(BaseModel):
    fx_px: float
    fy_px: float
    cx_px: float = Field(description="the contract's pixel coordinates (pixel centres at i + 0.5): OpenCV's cx + 0.5")
    cy_px: float


class DistortionOut(BaseModel):
    k1: float
    k2: float
    p1: float
    p2: float
    k3: float


class CalibratedCamera(BaseModel):
    """What a job's ``camera`` takes as it is; add ``position_m`` and an orientation."""

    intrinsics: IntrinsicsOut
    distortion: DistortionOut
    width_px: int
    height_px: int


class CalibrationView(BaseModel):
    file: str
    reprojection_error_px: float = Field(description="RMS over this image's corners")


class CalibrationPublic(BaseModel):
    """``POST /v1/calibrations``: the calibrated camera and how well it fits."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "camera": {"intrinsics": {"fx_px": 600.95, "fy_px": 630.91, "cx_px": 329.68, "cy_px": 249.07},
                   "distortion": {"k1": -0.0037, "k2": 0.0397, "p1": 0.0002, "p2": -0.0001, "k3": -0.05},
                   "width_px": 640, "height_px": 480},
        "reprojection_error_px": 0.079, "images_used": 6, "image_size": [640, 480],
        "views": [{"file": "view0.png", "reprojection_error_px": 0.052}],
        "images_without_chessboard": ["blurred.png"],
        "opencv": {"camera_matrix": [[600.95, 0.0, 329.18], [0.0, 630.91, 248.57], [0.0, 0.0, 1.0]],
                   "dist_coeffs": [-0.0037, 0.0397, 0.0002, -0.0001, -0.05],
                   "note": "OpenCV's pixel convention (pixel centres at integers): cx = cx_px - 0.5"}}]})
    camera: CalibratedCamera
    reprojection_error_px: float = Field(description="RMS reprojection error over every corner of every view (OpenCV's)")
    images_used: int = Field(description="images in which the chessboard was found")
    image_size: list[int] = Field(description="[width, height] in pixels")
    views: list[CalibrationView]
    images_without_chessboard: list[str]
    opencv: dict = Field(description="camera_matrix and dist_coeffs in OpenCV's own convention")


class EvaluationScores(BaseModel):
    tp: int
    fp: int
    fn: int
    tn: int
    precision: float | None = Field(description="TP / (TP + FP); null when nothing is predicted shadow")
    recall: float | None = Field(description="TP / (TP + FN); null when the truth has no shadow")
    f_beta: float | None = Field(description="(1 + β²) P R / (β² P + R), β² = 0.3")
    iou: float | None = Field(description="TP / (TP + FP + FN)")
    ber: float | None = Field(description="balanced error rate, percent: 100 (1 − (TP/(TP+FN) + TN/(TN+FP)) / 2)")
    shadow_error: float | None = Field(description="percent: 100 (1 − TP/(TP+FN))")
    non_shadow_error: float | None = Field(description="percent: 100 (1 − TN/(TN+FP))")
    accuracy: float | None = Field(description="(TP + TN) / pixels")
    ignored_pixels: int | None = Field(
        default=None, description="with ignore_penumbra: pixels left out of every count (penumbra value strictly "
                                  "between 0 and 255); null without it")


class EvaluationFrame(EvaluationScores):
    name: str = Field(description="the mask's file name, 000000.png")
    index: int | None = Field(default=None, description="the job's frame index")


class EvaluationOverall(EvaluationScores):
    frames: int = Field(description="frames scored; the counts are summed over them")


class EvaluationReport(BaseModel):
    """``POST /v1/jobs/{id}/evaluate``: scores of predicted masks against the job's cast-shadow masks."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "job_id": EXAMPLE_ID,
        "conventions": {"threshold": 127.5, "beta_squared": 0.3, "ber_units": "percent",
                        "overall": "from TP, FP, FN, TN summed over all frames"},
        "overall": {"frames": 2, "tp": 2900, "fp": 120, "fn": 340, "tn": 95000, "precision": 0.9603, "recall": 0.8951,
                    "f_beta": 0.9445, "iou": 0.8631, "ber": 5.3092, "shadow_error": 10.4938,
                    "non_shadow_error": 0.1262, "accuracy": 0.9953},
        "frames": [{"name": "000000.png", "index": 0, "tp": 1450, "fp": 60, "fn": 170, "tn": 47500,
                    "precision": 0.9603, "recall": 0.8951, "f_beta": 0.9445, "iou": 0.8631, "ber": 5.3,
                    "shadow_error": 10.49, "non_shadow_error": 0.13, "accuracy": 0.9953}],
        "plot_png_base64": "iVBORw0KGgo..."}]})
    job_id: str | None = None
    conventions: dict
    overall: EvaluationOverall
    frames: list[EvaluationFrame]
    plot_png_base64: str = Field(description="PNG of each frame's precision and recall against its index (like the paper's Fig. 10)")


class AssetPublic(BaseModel):
    """An uploaded mesh or image (``POST /v1/assets``, ``GET /v1/assets/{id}``)."""

    id: str = Field(description="SHA-256 of the file's bytes, hex")
    kind: str = Field(description='"mesh" or "image"')
    format: str = Field(description="obj, ply, stl, off, glb, png or jpeg")
    size_bytes: int
    vertices: int | None = Field(default=None, description="meshes: vertex count")
    triangles: int | None = Field(default=None, description="meshes: triangle count (faces triangulated)")
    bounds_m: list[list[float]] | None = Field(default=None, description="meshes: [[x0, y0, z0], [x1, y1, z1]], "
                                                                         "metres, in the file's own axes")
    footprint_hull_m: dict[str, list[list[float]]] | None = Field(
        default=None, description='meshes: the convex hull of the vertices seen from above, {"z": [[x, y], ...], "y": [[x, -z], '
                                  '...]} for each up_axis, in the file\'s units (apply scale, yaw_deg and position_m as the scene does)')
    width_px: int | None = Field(default=None, description="images: width")
    height_px: int | None = Field(default=None, description="images: height")
    mode: str | None = Field(default=None, description="images: Pillow's mode (RGB, L, RGBA, ...)")
class TaskAccepted(BaseModel):
    """``202`` for a queued calibration or evaluation: where to ask for its state."""

    id: str
    status_url: str


class TaskError(BaseModel):
    type: str = "value_error"
    loc: list[str | int]
    msg: str


class TaskStatus(BaseModel):
    id: str
    status: str = Field(description="queued, running, finished or failed")
    created_at: str | None = None
    started_at: str | None = None
    finished_at: str | None = None
    error: str | None = Field(default=None, description="why it failed")
    errors: list[TaskError] = Field(default_factory=list,
                                    description="when the input was at fault: FastAPI's 422 shape, naming the field")


class CalibrationStatus(TaskStatus):
    """``GET /v1/calibrations/{id}``."""

    result: CalibrationPublic | None = Field(default=None, description="the calibrated camera, once finished")


class EvaluationStatus(TaskStatus):
    """``GET /v1/jobs/{id}/evaluations/{eid}``."""

    job_id: str | None = None
    result: EvaluationReport | None = Field(default=None, description="the scores, once finished")


# --- camera pose from footage, time zones, warnings ----------------------------------


class WarningItem(BaseModel):
    """Something accepted that is probably not what was meant (the request still runs)."""

    loc: list[str | int] = Field(description="the field it is about, like a 422's loc")
    msg: str
    suggested: str | None = Field(default=None, description="a value that would silence it (e.g. the zone at the coordinates)")


_PIXEL = 1.0e6
"""Image coordinates beyond this many pixels are not a click in any frame."""


class PosePoint(BaseModel):
    model_config = ConfigDict(extra="forbid", allow_inf_nan=False)
    image_px: list[Number] = Field(min_length=2, max_length=2,
                                  description="[u, v] in the frame, pixels (column, row from the top; pixel centres at i + 0.5)")
    world_m: list[Number] = Field(min_length=3, max_length=3, description="[x, y, z] ENU metres")

    @model_validator(mode="after")
    def _bounded(self) -> "PosePoint":
        from shadowgt import settings as limits

        if any(abs(x) > _PIXEL for x in self.image_px):
            raise ValueError(f"image_px must lie within {_PIXEL:g} px of the origin")
        if any(abs(x) > limits.MAX_SCENE_EXTENT_M for x in self.world_m):
            raise ValueError(f"world_m must lie within {limits.MAX_SCENE_EXTENT_M:g} m of the origin")
        return self


class PoseRequest(BaseModel):
    """``POST /v1/camera-poses``: a calibrated camera and points seen in its footage."""

    model_config = ConfigDict(extra="forbid", allow_inf_nan=False, json_schema_extra={"examples": [{
        "intrinsics": {"fx_px": 600.0, "fy_px": 600.0, "cx_px": 320.0, "cy_px": 240.0},
        "width_px": 640, "height_px": 480,
        # Seen by a camera at [2, -6, 4] m looking at [2, 3, 0] m: the example solves.
        "points": [{"image_px": [151.2, 342.9], "world_m": [0, 0, 0]}, {"image_px": [488.8, 342.9], "world_m": [4, 0, 0]},
                   {"image_px": [415.3, 181.9], "world_m": [4, 6, 0]}, {"image_px": [224.7, 181.9], "world_m": [0, 6, 0]},
                   {"image_px": [320.0, 84.8], "world_m": [2, 3, 2.5]}]}]})
    intrinsics: Intrinsics
    distortion: Distortion | None = Field(default=None, description="OpenCV lens distortion; image_px are then raw-frame pixels")
    width_px: Count = Field(ge=1, le=MAX_IMAGE_SIDE_PX)
    height_px: Count = Field(ge=1, le=MAX_IMAGE_SIDE_PX)
    points: list[PosePoint] = Field(max_length=POSE_MAX_POINTS,
                                    description=f"at least 4 (RANSAC from 8 on), at most {POSE_MAX_POINTS}")


class PosePointResult(BaseModel):
    residual_px: float = Field(description="distance between image_px and the point reprojected with the pose, pixels")
    inlier: bool = Field(description="used in the fit (RANSAC keeps it); false for an outlier")


class PoseCamera(BaseModel):
    """A job's ``camera`` block, as it is: position, orientation and intrinsics."""

    position_m: list[float]
    rotation_matrix: list[list[float]]
    intrinsics: IntrinsicsOut
    distortion: DistortionOut | None = None
    width_px: int
    height_px: int


class PosePublic(BaseModel):
    """The solved pose."""

    position_m: list[float] = Field(description="camera centre, ENU metres")
    position_sigma_m: list[float | None] = Field(description="standard error of position_m per axis, metres (from the residuals)")
    rotation_matrix: list[list[float]] = Field(description="OpenCV's world → camera R (rows: right, down, forward in ENU)")
    rotation_deg: dict = Field(description="the same orientation as {yaw, pitch, roll}, degrees")
    reprojection_error_px: float = Field(description="RMS residual over the inliers, pixels")
    points: list[PosePointResult]
    outliers: list[int] = Field(description="indices of the points RANSAC left out")
    method: str = Field(description="solvePnP SQPnP + LM refinement, with RANSAC from 8 points")
    camera: PoseCamera = Field(description="paste into a job's camera (it carries rotation_matrix; no look_at_m)")
    warnings: list[WarningItem] = Field(default_factory=list, description="a pose the points fix poorly: points nearly on "
                                                                          "one line, a position uncertain by much, points "
                                                                          "bunched in the picture; each says where to add points")


class FootagePublic(BaseModel):
    """Footage uploaded as an input (``POST /v1/footage``, ``GET /v1/footage/{id}``): what it holds and its clock."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": EXAMPLE_ID, "kind": "video", "frames": 7500, "width_px": 1280, "height_px": 720,
        "start_utc": "2012-06-23T20:00:03Z", "end_utc": "2012-06-23T20:05:02.960000Z", "time_source": "container",
        "fps": 25.0, "variable_frame_rate": False, "rotation_deg": 0, "warnings": [], "filename": "cam.mp4",
        "created_at": "2026-12-12T08:00:00.000Z", "size_bytes": 18874368}]})
    id: str = Field(description="the footage's id: a job's time.footage, and the path below /v1/footage/")
    kind: str = Field(description='"video" or "stills" (a zip of JPEG, PNG or TIFF stills)')
    frames: int = Field(description="frames in the footage, numbered 0 to frames - 1 in presentation order (stills: by time)")
    width_px: int = Field(description="each frame's width as decoded (after the display rotation or EXIF orientation)")
    height_px: int
    start_utc: str = Field(description="the first frame's instant, UTC")
    end_utc: str = Field(description="the last frame's instant, UTC")
    time_source: str = Field(description='"container" (creation_time + pts), "exif" (DateTimeOriginal …) or '
                                         '"given" (the start field)')
    fps: float | None = Field(description="a video's mean frame rate (frames − 1 over the first-to-last span); null "
                                          "for stills and one-frame videos")
    variable_frame_rate: bool
    rotation_deg: int = Field(default=0, description="counter-clockwise display rotation applied (0, 90, 180, 270)")
    warnings: list[WarningItem] = Field(default_factory=list, description="accepted, but worth knowing (loc, msg)")
    filename: str | None = Field(default=None, description="the uploaded file's name")
    created_at: str
    size_bytes: int = Field(description="bytes kept for it (the file, its frame table, decoded frames): they count "
                                        "to the key's quota_bytes_per_key")


class FootageTime(BaseModel):
    """One row of a footage's frame table (``GET /v1/footage/{id}/times``)."""

    model_config = ConfigDict(json_schema_extra={"examples": [{"frame": 0, "pts_s": 0.0,
                                                               "time_utc": "2012-06-23T20:00:03.000000000Z"}]})
    frame: int = Field(description="the frame's number (0-based, presentation order)")
    pts_s: float = Field(description="video time from the first frame, seconds (before speedup); stills: real seconds")
    time_utc: str = Field(description="the frame's instant, UTC, to the nanosecond")
# --- fits: register the scene to labelled frames (POST /v1/fits) --------------------------

from typing import Literal  # noqa: E402

from shadowgt import settings as _limits  # noqa: E402


class CocoRle(BaseModel):
    """COCO run-length encoding of a mask: ``size`` [height, width], ``counts`` runs (or COCO's compressed text)."""

    model_config = ConfigDict(extra="forbid")
    size: list[Count] = Field(min_length=2, max_length=2, description="[height, width]: the camera's")
    counts: list[Count] | str = Field(description="run lengths from a 0 run, column by column (COCO's order), "
                                                  "or COCO's compressed RLE text")


CocoPolygons = list[list[Number]]
"""COCO polygons: each a flat list [x1, y1, x2, y2, ...] in pixels."""


class FitLabel(BaseModel):
    """One labelled frame: its instant (``time`` or ``footage_frame``), its cast-shadow mask (``mask``,
    ``polygons`` or ``labelme``) and optionally what not to score (``ignore`` or ``ignore_polygons``)."""

    model_config = ConfigDict(extra="forbid")
    time: str | None = Field(default=None, max_length=64,
                             description="ISO 8601, as the camera's clock shows it (before any clock_offset_s); "
                                         "without an offset, local time in location.timezone")
    footage_frame: Count | None = Field(default=None, ge=0, description="or: the frame's index in the request's frame "
                                                                        "table (a footage-timed request's footage frame)")
    mask: str | None = Field(default=None, max_length=64,
                             description="an image asset's id (POST /v1/assets): a binary PNG of the camera's size, "
                                         "255 where there is cast shadow, 0 elsewhere")
    polygons: CocoPolygons | CocoRle | None = Field(
        default=None, description="or: COCO segmentation, polygons [[x1, y1, x2, y2, ...], ...] in pixels (a pixel "
                                  "is inside when its centre is) or RLE")
    labelme: dict | None = Field(default=None, description="or: a LabelMe document (the JSON LabelMe saves): shapes "
                                                          "labelled 'shadow' are cast shadow, 'ignore' not scored")
    ignore: str | None = Field(default=None, max_length=64,
                               description="an image asset's id (POST /v1/assets): a binary PNG of the pixels not "
                                           "scored (255), such as people and cars")
    ignore_polygons: CocoPolygons | CocoRle | None = Field(default=None, description="or: the pixels not scored, "
                                                                                   "as COCO segmentation")


EXAMPLE_FIT = {
    "request": EXAMPLE_REQUEST,
    "labels": [{"time": "2012-06-23T16:00:00",
                "polygons": [[245.5, 239.5, 310.5, 267.5, 333.5, 269.5, 346.5, 262.5, 346.5, 258.5, 339.5, 252.5,
                              277.5, 228.5, 268.5, 239.5]]},
               {"time": "2012-06-23T17:30:00",
                "polygons": [[245.5, 239.5, 398.5, 312.5, 421.5, 316.5, 439.5, 308.5, 439.5, 302.5, 422.5, 290.5,
                              279.5, 229.5, 268.5, 239.5]]}],
    "free": {"time.clock_offset_s": [-600, 600], "scene.objects[0].height_m": [0.8, 1.2]},
    "holdout": [],
}


class FitCreate(BaseModel):
    """``POST /v1/fits``: a job request, labelled frames, the free parameters and their bounds."""

    model_config = ConfigDict(extra="forbid", json_schema_extra={"examples": [EXAMPLE_FIT]})
    request: JobRequest
    labels: list[FitLabel] = Field(min_length=1, max_length=_limits.MAX_FIT_LABELS)
    free: dict[str, list[Number]] = Field(
        min_length=1, max_length=_limits.MAX_FIT_PARAMETERS,
        description="path in the request → [low, high] in that field's unit, around the request's value: "
                    "camera.rotation_deg.yaw (.pitch, .roll), camera.position_m[0], camera.hfov_deg, "
                    "camera.intrinsics.fx_px, time.clock_offset_s, scene.objects[3].height_m, "
                    "scene.objects[2].yaw_deg, scene.objects[k].height_scale (buildings), ...")
    holdout: list[Count] = Field(default_factory=list, max_length=_limits.MAX_FIT_LABELS,
                                 description="label indices scored but not fitted")
    max_renders: Count | None = Field(default=None, ge=1, description="most candidate renders the fit may spend "
                                                                      "(default and at most max_fit_renders)")
    method: Literal["cmaes", "de-powell"] = Field(default="cmaes", description="the search for two or more free "
                                                                               "parameters (one is searched exactly)")


class FitScores(BaseModel):
    iou: float | None = Field(description="TP / (TP + FP + FN)")
    precision: float | None = Field(description="TP / (TP + FP)")
    recall: float | None = Field(description="TP / (TP + FN)")
    f_beta: float | None = Field(description="(1 + β²) P R / (β² P + R), β² = 0.3")


class FitBeforeAfter(BaseModel):
    before: FitScores
    after: FitScores


class FitFrame(FitBeforeAfter):
    label: int = Field(description="the label's index")
    name: str
    holdout: bool
    time_utc: str = Field(description="the sun's instant of the label: its time plus the fitted clock offset")


class FitOverall(BaseModel):
    fitted: FitBeforeAfter | None = Field(description="from the counts summed over the fitted labels")
    holdout: FitBeforeAfter | None = Field(description="the same over the held-out labels (null without)")


class FitParameter(BaseModel):
    name: str = Field(description="the free parameter's path")
    nominal: float
    fitted: float
    uncertainty: float | None = Field(description="in the field's unit: the change that raises the objective by its "
                                                  "noise (null: not identifiable)")
    low: float
    high: float
    at_bound: bool
    identifiable: bool


class FitResultPublic(BaseModel):
    request: dict = Field(description="the fitted request: POST it to /v1/jobs")
    parameters: list[FitParameter]
    frames: list[FitFrame]
    overall: FitOverall
    objective: dict = Field(description="1 − mean IoU over the fitted labels, before and after, at the finest level")
    warnings: list[WarningItem]
    renders: int = Field(description="candidate renders spent (each: all fitted labels of one candidate)")
    elapsed_s: float
    search: dict = Field(description="the method, its resolution levels and what each spent")
    plot_url: str = Field(description="precision and recall per label, before and after (PNG)")


class FitProgress(BaseModel):
    stage: str = Field(description="probe, search, profile or score")
    renders: int
    max_renders: int
    fraction: float = Field(description="renders / max_renders (the search may end well before)")
    best_objective: float | None


class FitStatus(TaskStatus):
    """``GET /v1/fits/{id}``."""

    status: str = Field(description="queued, running, finished, failed or canceled")
    progress: FitProgress | None = None
    result: FitResultPublic | None = Field(default=None, description="once finished")
