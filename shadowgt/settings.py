"""One place for shadowgt's limits, defaults and environment settings.

Module constants are the defaults, named with their units; :class:`Settings`
reads the environment (``REDIS_URL``, ``SHADOWGT_DATA_DIR``, ``SHADOWGT_POVRAY``
and the ``SHADOWGT_*`` limits) once, through pydantic-settings.
"""

from __future__ import annotations

import difflib
import os
from functools import lru_cache
from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator
from pydantic_settings import BaseSettings, SettingsConfigDict

from shadowgt.errors import SettingsError

# --- request limits -------------------------------------------------------
MAX_FRAMES_PER_JOB = 1_000_000
"""Frames a job may plan after the daily window (the paper's urban week is 17,640; a year
every 30 s within a daily window fits). Chunks are fed lazily and frame results packed, so a
job this size costs the API and Redis about what a small one does (``bench/growth.py``)."""
MAX_TIME_STEPS = 2_000_000
"""Time steps from start to end before the daily window is applied (bounds planning)."""
MAX_IMAGE_SIDE_PX = 4096
MAX_IMAGE_PIXELS = 4096 * 3072
MAX_OBJECTS_PER_SCENE = 5_000
MAX_PRISM_VERTICES = 256
MAX_SCENE_EXTENT_M = 1.0e6
"""No coordinate may lie further than this from the origin."""
MIN_OBJECT_SIZE_M = 1.0e-6
MIN_TEXTURE_TILE_M = 1.0e-3
"""Smallest side of a texture tile (``texture.size_m``): a millimetre."""
MAX_TEXTURE_TILE_M = 1.0e4
"""Largest side of a texture tile: 10 km, one tile over any scene worth texturing."""
MAX_TEXTURES_PER_SCENE = 16
"""Distinct texture images a scene may use (each is copied into every POV-Ray process that renders images)."""
MAX_BODY_BYTES = 8 * 1024 * 1024
"""Largest request body the API reads."""
MAX_ACTIVE_JOBS_PER_KEY = 20
"""Queued or running jobs one API key (or the open service) may have at once."""
MIN_TIME_STEP_S = 1.0e-3
"""Shortest step between frames: planning works in nanoseconds, and a step of 1e-12 s rounds to 0 ns."""
MIN_TIME_YEAR = 1678
MAX_TIME_YEAR = 2261
"""Years a start or end may have: pandas' nanosecond timestamps span 1677-09-21 to 2262-04-11."""
MAX_TIME_INSTANTS = 100_000
"""Instants a ``time: {"instants": [...]}`` list may hold (about 3.5 MB of JSON)."""
MAX_CLOCK_OFFSET_S = 100 * 366 * 86400.0
"""Largest ``|clock_offset_s|``: a century (a camera clock never set may read 2000-01-01, or 1970)."""
MAX_PINHOLE_SLOPE = 1.0e6
"""Largest ``|u − cx| / fx`` (and ``|v − cy| / fy``) at the image's edges: every pixel's ray within
89.99994° of the optical axis (an hfov of 179.9999°), so POV-Ray's camera vectors stay finite."""
MIN_PINHOLE_SLOPE = 1.0e-8
"""Smallest ``max |u − cx| / fx`` (and rows alike) at the image's edges: an hfov of about 1.1e-6°
(intrinsics, bounded to fx ≤ 1e7 px, stay above it at any image size). A
narrower view (an hfov of 5e-324°, say) makes POV-Ray's ``right`` vector round to zero, or ``tan`` to 0."""
MAX_ERROR_INPUT_CHARS = 200
"""A 422 echoes at most this much of the offending input (the body itself may be 8 MiB)."""
MAX_ERRORS_REPORTED = 20
"""A 422 lists at most this many errors (5,000 bad objects would be 5,000), then says how many more."""

# --- request bodies -------------------------------------------------------
BODY_TIMEOUT_S = 20.0
"""Seconds a client has to send a whole request body; a slower (trickled) body gets 408 and is cut."""
MAX_CONCURRENT_UPLOADS = 8
"""Requests with a body the API reads and handles at once (all keys): more wait for none, they get 503."""
MAX_UPLOADS_PER_KEY = 4
"""Requests with a body one API key (or, without keys, one client address) may have in flight: more get 429."""
MAX_DRAIN_BYTES = 64 * 1024 * 1024
"""Before a 413 (or 401) the API reads and discards up to this much of the refused body, so clients that
send the whole body before reading (Python's urllib) see the answer instead of a connection reset."""

# --- assets (uploaded meshes and images) -----------------------------------
MAX_ASSET_BYTES = 64 * 1024 * 1024
"""Largest uploaded asset file (``POST /v1/assets`` alone may send a body this big)."""
MAX_MESH_TRIANGLES = 2_000_000
"""Largest mesh accepted, in triangles after triangulation."""
MAX_GLB_NODE_INSTANCES = 10_000
"""Node instances a GLB's scene graph may hold (counted from its JSON before parsing: trimesh copies the
mesh once an instance, about 1.3 ms each, so 60,000 instances of one triangle took 80 s and 1.8 GB)."""
MAX_GLB_ACCESSOR_BYTES = 512 * 1024 * 1024
"""Bytes a GLB's accessors may declare in all (accessors may share a buffer view: each is read on its own)."""
ASSET_PARSE_CPU_S = 60.0
"""CPU seconds one upload's parse may use (trimesh or Pillow, in a bounded process: shadowgt.bounded)."""
ASSET_PARSE_MEMORY_BYTES = 2 * 1024**3
"""Address space that process may map on top of its imports, bytes (a 500,000-triangle STL takes about
300 MB resident; 2 GiB reads any mesh under the triangle limit)."""
ASSET_PARSE_TIMEOUT_S = 120.0
"""Wall-clock seconds one upload's parse may take, the process's start included."""
ASSET_PARSES_AT_ONCE = 4
"""Bounded parses the API runs at once, all keys (each may map ``ASSET_PARSE_MEMORY_BYTES``)."""
MAX_ASSETS_PER_KEY = 1_000
"""Assets one key may keep (an asset uploaded by two keys counts for each)."""
MAX_ASSET_BYTES_PER_KEY = 10 * 1024**3
"""Bytes of assets one key may keep (the file and its parsed mesh); they count to its quota too."""
ASSET_RETENTION_DAYS = 30.0
"""A key's claim on an asset expires this long after the key last uploaded it or submitted a job or
preview that uses it, unless one of its queued or running jobs uses it; an asset no key claims is removed."""

# --- real scenes (meshes, buildings from maps, terrain) --------------------
MAX_MESH_SCALE = 1.0e6
"""Largest ``scale`` of a mesh object (file units → metres)."""
MAX_POLYGON_HOLES = 64
"""Interior rings (courtyards) of one prism footprint or building polygon."""
MAX_BUILDING_FEATURES = 5_000
"""GeoJSON features of one ``buildings`` object."""
MAX_BUILDING_POLYGONS = 10_000
"""Polygons (a MultiPolygon counts each) of one ``buildings`` object."""
MAX_BUILDING_VERTICES = 200_000
"""Ring positions of one ``buildings`` object, over all its polygons."""
MAX_BUILDING_HEIGHT_M = 1_000.0
"""Tallest building a GeoJSON height may give (the tallest built is 828 m)."""
MAX_INSTANCE_IDS = 65_535
"""Instances a scene may have with ``output.instances`` (objects, a ``buildings`` object one a
feature): the id PNGs are 16-bit, and 0 is the ground."""
MAX_HEIGHTFIELD_SIDE = 1_025
"""Rows or columns of ``scene.ground.heightfield.elevations_m``."""
MAX_HEIGHTFIELD_SAMPLES = 262_144
"""Samples (rows × columns) of a heightfield: about 520,000 triangles."""

# --- job state, storage and retention ---------------------------------------
CHUNKS_AHEAD = 32
"""Chunks of one job on the render queue at once: the POST feeds this many, each chunk that ends
feeds the next, so the queue never holds a big job's thousands of chunks."""
MAX_FRAMES_PAGE = 10_000
"""Largest ``limit`` of ``GET /v1/jobs/{id}/frames``."""
FRAMES_BLOCK = 5_000
"""Frames planned and encoded at a time when the whole frame table is streamed (flat memory)."""
QUOTA_BYTES_PER_KEY = 200 * 1024**3
"""Bytes of files a key's jobs may keep in the data directory (200 GiB); purge jobs to free space."""
MIN_FREE_DISK_BYTES = 2 * 1024**3
"""New jobs are refused (507) while the data directory's file system has less free than this."""
RETENTION_DAYS = 30.0
"""Finished (or failed, canceled) jobs older than this are purged, files and state."""
SWEEP_INTERVAL_S = 3600.0
"""How often (at most) workers look for jobs past their retention."""
ORPHAN_GRACE_S = 600.0
"""A job folder with no job in Redis is removed by the sweep once it is this old (a purged job's
last chunk may still have been writing)."""
MAX_ACTIVE_CALIBRATIONS_PER_KEY = 2
"""Queued or running calibrations one key may have (one 4096 × 3072 image takes ~14 s and ~3 GB)."""
MAX_ACTIVE_EVALUATIONS_PER_KEY = 2
"""Queued or running evaluations one key may have."""
MAX_ACTIVE_PREVIEWS_PER_KEY = 4
"""Queued or running lab previews one key may have (a person checks one frame at a time)."""
# --- fits (POST /v1/fits, shadowgt.fit) --------------------------------------
MAX_ACTIVE_FITS_PER_KEY = 2
"""Queued or running fits one key may have (a fit keeps a worker busy for minutes)."""
MAX_FIT_RENDERS = 3000
"""Most candidate renders (each: every labelled frame of one candidate scene) a fit may spend, the
default and the most a fit may ask for (``max_renders``); ``SHADOWGT_MAX_FIT_RENDERS``."""
MIN_FIT_RENDERS = 20
"""Fewest renders a fit may be given: the probe, the before and after, and a search."""
MAX_FIT_LABELS = 64
"""Labelled frames a fit may take."""
MAX_FIT_PARAMETERS = 12
"""Free parameters a fit may have."""
# --- camera pose from footage (POST /v1/camera-poses) ----------------------
POSE_MIN_POINTS = 4
"""Fewest 2D–3D points a pose is solved from (SQPnP needs 3; a fourth removes the ambiguity)."""
POSE_MAX_POINTS = 500
"""Most points one pose request may carry (solved in the API's thread pool: milliseconds)."""
POSE_RANSAC_MIN_POINTS = 8
"""From this many points on, RANSAC separates outliers before the fit."""
POSE_RANSAC_THRESHOLD_PX = 3.0
"""RANSAC: a point reprojecting further than this (pixels) is an outlier."""
POSE_RANSAC_ITERATIONS = 500
POSE_MAX_RMS_PX = 10.0
"""A best pose whose RMS reprojection error (over the inliers) is larger fits no camera: refused.
OpenCV keeps every point in front of the camera, so points that only fit behind it end here."""
POSE_COLLINEAR_RATIO = 1e-4
"""Points whose second principal extent is below this share of the first lie on one line (refused:
at 1e-5 m across a metre no solver gives a pose worth having, and OpenCV's may fail outright)."""
POSE_WARN_LINE_RATIO = 0.05
"""Points whose second principal extent is below this share of the first lie nearly on one line: the
pose is solved, with a warning saying where to add points."""
POSE_WARN_SIGMA_SHARE = 0.05
"""A solved position whose standard error exceeds this share of its distance to the points is warned of."""
POSE_WARN_PICTURE_SHARE = 0.05
"""Points whose bounding box covers less than this share of the picture are warned of."""

# --- footage (POST /v1/jobs/{id}/footage) ----------------------------------
MAX_FOOTAGE_FRAMES = 100_000
"""Frames one footage zip may hold (a job's frame limit)."""
MAX_FOOTAGE_MEMBER_BYTES = 64 * 1024 * 1024
"""Largest uncompressed frame in a footage zip."""
MAX_FOOTAGE_MEMBER_RATIO = 200
"""Largest uncompressed ÷ compressed size of one footage frame in its zip. PNG and JPEG frames are
compressed already (about 1:1 in a zip; an all-black PNG about 35:1); a frame padded with zeros,
a zip bomb, is about 1000:1."""
MAX_FOOTAGE_TOTAL_BYTES = 256 * 1024 * 1024
"""Largest sum of a footage zip's uncompressed frames: what storing one upload writes. The body is at
most ``max_body_bytes`` (8 MiB) and frames barely compress, so real uploads stay far below."""
FOOTAGE_TINT_RGB = (255, 40, 40)
"""Colour the cast shadows are tinted with over real footage."""
FOOTAGE_TINT_ALPHA = 0.45
"""How strongly the tint covers a shadowed footage pixel."""
FOOTAGE_OUTLINE_RGB = (255, 255, 0)
"""Colour of the objects' outlines drawn over real footage."""

# --- footage as an input (shadowgt.footage: probe, times, decode) ----------
FOOTAGE_MAX_VIDEO_FRAMES = 1_100_000
"""Frames (video packets) a probe reads at most: ten hours at 30 frames/s. A longer video is refused
(``file``) before its frame table grows past ~40 MB; cut it into parts."""
FOOTAGE_MAX_STILLS = MAX_FOOTAGE_FRAMES
"""Stills one footage zip or folder may hold."""
FOOTAGE_MAX_STILL_BYTES = MAX_FOOTAGE_MEMBER_BYTES
"""Largest still (uncompressed, in a zip) a probe reads."""
FOOTAGE_MAX_STILLS_BYTES = 8 * 1024**3
"""Largest sum of a stills zip's uncompressed members (what probing it inflates): 8 GiB, 4,000
stills of 2 MB."""
FOOTAGE_MAX_ZIP_RATIO = 200
"""Largest uncompressed / compressed size of one zip member: JPEG, PNG and compressed TIFF stills
shrink little in a zip; a zip bomb is about 1000:1 (the evaluation zip's rule)."""
FOOTAGE_REORDER_WINDOW = 16
"""Frames a video's presentation order may lie from its decode order (H.264 reorders at most 16):
pts further out of order are sorted with a warning, and such a video is decoded without seeking."""
FOOTAGE_MAX_SPEEDUP = 1.0e7
"""Largest ``speedup`` (real seconds a second of video): a frame a day played at 25 frames/s is 2.16e6."""
FOOTAGE_DECODE_THREADS = 4
"""Decoder threads a video is decoded with at most: each holds a picture in flight (a 1080p frame is 3 MB),
so this bounds a worker's memory as much as its speed."""
FOOTAGE_MAX_SEEK_RETRIES = 4
"""Keyframes a seek steps back when the demuxer lands past the wanted frame, before decoding from the start."""
MAX_FOOTAGE_BYTES = 4 * 1024**3
"""Largest ``POST /v1/footage`` upload (a video, or a zip of stills): streamed to the data directory,
never held in memory (``SHADOWGT_MAX_FOOTAGE_BYTES``). An hour of 1080p H.264 at 2 Mbit/s is 0.9 GB."""
FOOTAGE_UPLOAD_MIN_BYTES_PER_S = 256 * 1024
"""Past ``body_timeout_s``, a footage upload must keep arriving at this rate on average (a 4 GiB
video may take minutes; a byte trickled every second never ends): else a 408."""
FOOTAGE_PROBE_CPU_S = 120.0
"""CPU seconds one footage probe may use (a bounded process: an hour of 30 frames/s probes in ~4 s)."""
FOOTAGE_PROBE_MEMORY_BYTES = 1024**3
"""Address space a footage probe or frame decode may map on top of its imports, bytes."""
FOOTAGE_PROBE_TIMEOUT_S = 240.0
"""Wall-clock seconds one footage probe may take, the process's start included."""
FOOTAGE_FRAME_TIMEOUT_S = 60.0
"""Wall-clock (and CPU) seconds one frame decode for ``GET /v1/footage/{id}/frames/{n}.png`` may take."""
FOOTAGE_PROBES_AT_ONCE = 2
"""Bounded footage probes and frame decodes the API runs at once, all keys; more answer 503."""

# --- sun ------------------------------------------------------------------
DEFAULT_TEMPERATURE_C = 12.0
"""Air temperature for the refraction correction when the request gives none."""

# --- rendering ------------------------------------------------------------
POVRAY_TIMEOUT_S = 120.0
"""Wall-clock limit of one POV-Ray process (one batch of frames)."""
POVRAY_FRAME_TIMEOUT_S = 30.0
"""Extra wall-clock allowance per frame in a batch."""
FRAMES_PER_POVRAY_PROCESS = 24
"""Most frames one POV-Ray process renders (animation mode amortises its start-up); a sequence is
spread over the processes first, so this bounds long sequences only. 24 rather than 8: each process
then starts once in a 301-frame sequence at 16 processes, 1.36× less CPU a mask frame
(docs/BENCHMARKS.md, section H). When every pass is a mask pass, these are packed frames of
MASK_SUNS_PER_POVRAY_FRAME suns each."""
OCCLUDER_RAY_OFFSET_UNITS = 1.0e-3
"""How far towards the sun a nearest-occluder query ray starts from the point seen, POV-Ray units (the
scene spans about 100): clear of the receiver it starts on, whose point the depth pass gives to about
1e-6 and POV-Ray's single-precision mesh vertices to about 1e-5 (shadowgt.occluder)."""
OCCLUDER_RAYS_PER_RENDER = 65536
"""Rays of one nearest-occluder render, its image one row of them: POV-Ray 3.7's mesh camera numbers
the pixels of a second row one short (pixel (1, 0) shoots face W - 1), the first row exactly."""
MASK_SUNS_PER_POVRAY_FRAME = 48
"""Suns whose cast shadows one POV-Ray frame holds (``SHADOWGT_MASK_SUNS_PER_FRAME``): each camera ray
is traced once for all of them, each sun adds only its shadow rays. 1 renders a frame a sun. A sun's
cast shadow alone is one bit (shadowgt.passes.render_cast_shadows), so a frame holds 48 (three 16-bit
channels); where the whole exact-mask pass is read (the attached-shadow mask), a sun takes two bits
and a frame holds at most 16 (shadowgt.passes.render_mask_passes). 16 suns a frame gave masks alone
2.98× the frames/s of 1 on the paper's cylinder (docs/BENCHMARKS.md, section H); 48 gave 1.39× the
frames/s of 16 on its 301 frames and par on 40 suns, in one run on a loaded machine (section I)."""
MAX_SUNS_PER_POVRAY_FRAME = 48
"""The most suns a POV-Ray frame can hold: three channels of 16 bits, one bit a sun's cast shadow."""
SPREAD_MIN_SUNS = 16
"""A job's suns fit in fewer packed frames than there are CPUs (40 suns, 48 a frame): they are still
spread over one POV-Ray process a CPU, as long as each gets this many (a process traces on one CPU,
and starting one costs about as much CPU as tracing a 16-sun frame of the paper's cylinder)."""
REGION_MAX_WINDOWS = 4
"""Most rectangles a batch's shadow region is cut into, each traced by a POV-Ray process of its own
(``shadowgt.region.cover_rectangles``): on the urban block 4 trace 37 % fewer pixels than one box."""
WINDOW_COST_PX = 20_000
"""What one more POV-Ray process costs, in traced pixels: its start-up, about 10–15 ms of CPU, traces
15,000–25,000 pixels of a mask pass (0.6–1 µs a pixel). A batch's region is cut into one more window
only when that saves this many pixels summed over the batch's frames."""
PENUMBRA_PROCESS_COST_SUN_PX = 250_000
"""What one more POV-Ray process costs the penumbra, in traced sun-pixels (a pixel under one packed sun): its
start-up took about 0.1 s of CPU, and a sun-pixel about 0.4 µs, on bench/truth_cost.py's scenes (2026-12).
A frame's disc samples are split into one more window only where that saves this many sun-pixels."""
IMAGES_METHOD = "deferred"
"""How beauty images are made (``SHADOWGT_IMAGES_METHOD``): ``"deferred"`` composes them from buffers
rendered once a sequence and each frame's exact mask (``shadowgt.shading``); ``"direct"`` renders two
more POV-Ray passes a frame. Requests deferred shading cannot reproduce render directly either way."""
IMAGES_SUPERSAMPLE = 3
"""Sub-samples a pixel side of anti-aliased deferred images (``output.antialias``): the buffers and each
frame's exact-mask pass are rendered this many times finer a side, composed sub-sample by sub-sample and
box-filtered in linear light. Odd, so a pixel's centre sub-sample is the ray of its pixel centre and the
exact mask is read from those, unchanged."""
IMAGES_SUPERSAMPLED_MAX_SAMPLES = MAX_IMAGE_PIXELS
"""Anti-aliased images are deferred up to this many sub-samples a frame (the canvas's pixels ×
``IMAGES_SUPERSAMPLE``²: 1365 × 1024 images), so a frame's supersampled mask pass holds no more than
the largest canvas's (and the buffers about 320 MB); larger ones render directly."""
SANDBOX = "bwrap"
"""How POV-Ray is confined: ``"bwrap"`` (bubblewrap) or ``"off"`` (``SHADOWGT_SANDBOX``)."""
SANDBOX_CHECK_TIMEOUT_S = 10.0
"""Limit of the trivial sandboxed command a worker runs at start."""
CANCEL_POLL_S = 0.25
"""How often a running chunk looks whether its job was canceled (and POV-Ray waits look at that)."""
POVRAY_OUTPUT_POLL_S = 0.01
"""How often a POV-Ray wait looks whether every frame file is written in full: POV-Ray 3.7 then
spends about 0.3 s more in timed polls between its threads before it exits, and is not waited for."""
SKY_AMBIENT = 0.2
"""Share of a surface's albedo lit by the sky in the beauty images (linear)."""
SUN_INTENSITY = 0.8
"""Direct sun on a surface facing it, in the beauty images (linear)."""


def usable_cpus() -> int:
    """The CPUs this process may use (containers, taskset)."""
    try:
        return max(1, len(os.sched_getaffinity(0)))
    except AttributeError:
        return os.cpu_count() or 1


def default_render_processes() -> int:
    """POV-Ray processes run at once: POV-Ray 3.7 mostly waits, so oversubscribe."""
    return max(2, 8 * usable_cpus())


class Settings(BaseSettings):
    """Settings read from the environment."""

    model_config = SettingsConfigDict(env_prefix="", extra="ignore")

    redis_url: str | None = Field(default=None, alias="REDIS_URL")
    data_dir: Path = Field(default=Path("./data"), alias="SHADOWGT_DATA_DIR")
    povray: str = Field(default="povray", alias="SHADOWGT_POVRAY")
    render_processes: int = Field(default_factory=default_render_processes, alias="SHADOWGT_RENDER_PROCESSES", ge=1, le=256)
    frames_per_process: int = Field(default=FRAMES_PER_POVRAY_PROCESS, alias="SHADOWGT_FRAMES_PER_PROCESS", ge=1, le=1000)
    mask_suns_per_frame: int = Field(default=MASK_SUNS_PER_POVRAY_FRAME, alias="SHADOWGT_MASK_SUNS_PER_FRAME", ge=1, le=MAX_SUNS_PER_POVRAY_FRAME)
    images_method: str = Field(default=IMAGES_METHOD, alias="SHADOWGT_IMAGES_METHOD", pattern="^(deferred|direct)$")
    povray_timeout_s: float = Field(default=POVRAY_TIMEOUT_S, alias="SHADOWGT_POVRAY_TIMEOUT_S", gt=0)
    api_keys: str | None = Field(default=None, alias="SHADOWGT_API_KEYS", description="comma-separated API keys")
    max_body_bytes: int = Field(default=MAX_BODY_BYTES, alias="SHADOWGT_MAX_BODY_BYTES", gt=0)
    max_active_calibrations_per_key: int = Field(default=MAX_ACTIVE_CALIBRATIONS_PER_KEY,
                                                 alias="SHADOWGT_MAX_ACTIVE_CALIBRATIONS_PER_KEY", ge=1)
    max_active_evaluations_per_key: int = Field(default=MAX_ACTIVE_EVALUATIONS_PER_KEY,
                                                alias="SHADOWGT_MAX_ACTIVE_EVALUATIONS_PER_KEY", ge=1)
    max_active_previews_per_key: int = Field(default=MAX_ACTIVE_PREVIEWS_PER_KEY,
                                             alias="SHADOWGT_MAX_ACTIVE_PREVIEWS_PER_KEY", ge=1)
    max_active_fits_per_key: int = Field(default=MAX_ACTIVE_FITS_PER_KEY, alias="SHADOWGT_MAX_ACTIVE_FITS_PER_KEY", ge=1)
    max_fit_renders: int = Field(default=MAX_FIT_RENDERS, alias="SHADOWGT_MAX_FIT_RENDERS", ge=MIN_FIT_RENDERS,
                                 description="most candidate renders one fit of a key may spend")
    sandbox: Literal["bwrap", "off"] = Field(default=SANDBOX, alias="SHADOWGT_SANDBOX")
    max_active_jobs_per_key: int = Field(default=MAX_ACTIVE_JOBS_PER_KEY, alias="SHADOWGT_MAX_ACTIVE_JOBS_PER_KEY", ge=1)
    max_asset_bytes: int = Field(default=MAX_ASSET_BYTES, alias="SHADOWGT_MAX_ASSET_BYTES", gt=0)
    max_mesh_triangles: int = Field(default=MAX_MESH_TRIANGLES, alias="SHADOWGT_MAX_MESH_TRIANGLES", gt=0)
    asset_parse_cpu_s: float = Field(default=ASSET_PARSE_CPU_S, alias="SHADOWGT_ASSET_PARSE_CPU_S", gt=0, le=3600,
                                     allow_inf_nan=False)
    asset_parse_memory_bytes: int = Field(default=ASSET_PARSE_MEMORY_BYTES, alias="SHADOWGT_ASSET_PARSE_MEMORY_BYTES",
                                          gt=0)
    asset_parse_timeout_s: float = Field(default=ASSET_PARSE_TIMEOUT_S, alias="SHADOWGT_ASSET_PARSE_TIMEOUT_S", gt=0,
                                         le=3600, allow_inf_nan=False)
    max_assets_per_key: int = Field(default=MAX_ASSETS_PER_KEY, alias="SHADOWGT_MAX_ASSETS_PER_KEY", ge=0,
                                    description="assets; 0 means no bound")
    max_asset_bytes_per_key: int = Field(default=MAX_ASSET_BYTES_PER_KEY, alias="SHADOWGT_MAX_ASSET_BYTES_PER_KEY",
                                         ge=0, description="bytes; 0 means no bound")
    max_footage_bytes: int = Field(default=MAX_FOOTAGE_BYTES, alias="SHADOWGT_MAX_FOOTAGE_BYTES", gt=0,
                                   description="bytes: the largest POST /v1/footage upload")
    footage_probe_cpu_s: float = Field(default=FOOTAGE_PROBE_CPU_S, alias="SHADOWGT_FOOTAGE_PROBE_CPU_S", gt=0,
                                       le=3600, allow_inf_nan=False)
    footage_probe_memory_bytes: int = Field(default=FOOTAGE_PROBE_MEMORY_BYTES,
                                            alias="SHADOWGT_FOOTAGE_PROBE_MEMORY_BYTES", gt=0)
    footage_probe_timeout_s: float = Field(default=FOOTAGE_PROBE_TIMEOUT_S, alias="SHADOWGT_FOOTAGE_PROBE_TIMEOUT_S",
                                           gt=0, le=3600, allow_inf_nan=False)
    asset_retention_days: float = Field(default=ASSET_RETENTION_DAYS, alias="SHADOWGT_ASSET_RETENTION_DAYS", ge=0,
                                        le=36500, allow_inf_nan=False, description="days; 0 keeps assets forever")
    body_timeout_s: float = Field(default=BODY_TIMEOUT_S, alias="SHADOWGT_BODY_TIMEOUT_S", gt=0, le=3600)
    max_concurrent_uploads: int = Field(default=MAX_CONCURRENT_UPLOADS, alias="SHADOWGT_MAX_CONCURRENT_UPLOADS", ge=1)
    max_uploads_per_key: int = Field(default=MAX_UPLOADS_PER_KEY, alias="SHADOWGT_MAX_UPLOADS_PER_KEY", ge=1)
    quota_bytes_per_key: int = Field(default=QUOTA_BYTES_PER_KEY, alias="SHADOWGT_QUOTA_BYTES_PER_KEY", ge=0,
                                     description="bytes; 0 means no quota")
    min_free_disk_bytes: int = Field(default=MIN_FREE_DISK_BYTES, alias="SHADOWGT_MIN_FREE_DISK_BYTES", ge=0)
    retention_days: float = Field(default=RETENTION_DAYS, alias="SHADOWGT_RETENTION_DAYS", ge=0, le=36500,
                                  allow_inf_nan=False, description="days; 0 keeps jobs forever")
    sweep_interval_s: float = Field(default=SWEEP_INTERVAL_S, alias="SHADOWGT_SWEEP_INTERVAL_S", gt=0,
                                    allow_inf_nan=False)
    chunks_ahead: int = Field(default=CHUNKS_AHEAD, alias="SHADOWGT_CHUNKS_AHEAD", ge=1, le=10_000)
    guide_dir: Path | None = Field(default=None, alias="SHADOWGT_GUIDE_DIR",
                                   description="the built guide served at /guide/; unset: the checkout's site/, "
                                               "else <prefix>/share/shadowgt/guide")

    @model_validator(mode="before")
    @classmethod
    def _no_unknown_variables(cls, data):
        # SettingsError is no ValueError, so pydantic lets it through as it is.
        check_environment(os.environ)
        return data


ENV_PREFIX = "SHADOWGT_"
SCRIPT_VARIABLES = frozenset({"SHADOWGT_PORT"})
"""``SHADOWGT_*`` variables the shell scripts read (``scripts/run-example.sh``), not settings."""


def known_variables() -> list[str]:
    """Every ``SHADOWGT_*`` variable :class:`Settings` reads."""
    return sorted(f.alias for f in Settings.model_fields.values() if f.alias and f.alias.startswith(ENV_PREFIX))


def check_environment(environ) -> None:
    """Refuse a ``SHADOWGT_*`` variable that no setting reads (a typo would otherwise pass silently).

    Raises
    ------
    SettingsError
        Naming the variable and the closest valid one (difflib), e.g. ``SHADOWGT_DATADIR``
        → ``SHADOWGT_DATA_DIR``.
    """
    known = known_variables()
    unknown = sorted(k for k in environ
                     if k.upper().startswith(ENV_PREFIX) and k not in known and k not in SCRIPT_VARIABLES)
    if not unknown:
        return
    lines = []
    for name in unknown:
        close = difflib.get_close_matches(name.upper(), known, n=1, cutoff=0.6)
        lines.append(f"{name}: no such setting" + (f"; did you mean {close[0]}?" if close else
                                                   f" (known: {', '.join(known)})"))
    raise SettingsError("unknown shadowgt environment variable(s): " + "; ".join(lines))



@lru_cache(maxsize=1)
def get_settings() -> Settings:
    return Settings()
