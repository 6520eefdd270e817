"""shadowgt: ground-truth shadow masks of static objects outdoors, under the real sun.

A job request names a place, a time range, a camera and a scene; shadowgt
locates the sun at each time step (NREL's SPA through pvlib), has POV-Ray
render each frame and writes exact cast-shadow masks (and, on request, the
paper's shadow/no-shadow image pairs) [1]_.

The Python API::

    import shadowgt
    req = shadowgt.JobRequest.model_validate(json.load(open("examples/paper_cylinder.json")))
    shadowgt.sun_table(req)                       # the planned frames and the sun (a DataFrame)
    result = shadowgt.render(req, "out/")         # masks/, images/, shadowless/, frames.csv
    shadowgt.evaluate("out/", "predicted/")       # precision, recall, IoU, BER
    shadowgt.footage_times("cam.mp4")             # frame, pts_s, time_utc of a video or stills (shadowgt.footage)
    shadowgt.fit(req, "labels/", free={"camera.rotation_deg.yaw": [-5, 5]})   # register the scene to footage

The package is the domain; ``service`` (HTTP) and ``worker`` (RQ) import it and
never each other.

Exceptions (:mod:`shadowgt.errors`)::

    ShadowgtError
    ├── RenderError
    │   ├── PovrayNotFound
    │   ├── PovrayFailed
    │   ├── PovrayTimeout
    │   ├── PovrayOutputInvalid
    │   └── SceneRejected
    ├── StorageError
    ├── JobNotFound
    ├── FootageError
    └── FitError

References
----------
.. [1] Isaza, C., Salas, J. and Raducanu, B. (2013). Rendering ground truth
   data sets to detect shadows cast by static objects in outdoors.
   Multimedia Tools and Applications.
"""

from shadowgt.api import Evaluation, RenderResult, evaluate, render, sun_table
from shadowgt.errors import (
    FitError,
    FootageError,
    JobNotFound,
    PovrayFailed,
    PovrayNotFound,
    PovrayOutputInvalid,
    PovrayTimeout,
    RenderError,
    SceneRejected,
    ShadowgtError,
    StorageError,
)
from shadowgt.evaluation import EvaluationError
from shadowgt.request import JobRequest, RequestFieldError

__version__ = "0.2.0"


def __getattr__(name: str):
    # shadowgt.footage_times loads the footage package on first use: `import shadowgt` (and so
    # every command line start) stays as it was.
    if name == "footage_times":
        from shadowgt.footage.probe import footage_times

        return footage_times
    if name in ("fit", "FitResult"):
        # shadowgt.fit is the fit package, itself callable as the fit function (shadowgt.fit.fit), so
        # that shadowgt.fit(...) and its modules (shadowgt.fit.labels, ...) are both at hand.
        import importlib

        module = importlib.import_module("shadowgt.fit")
        return module if name == "fit" else module.FitResult
    raise AttributeError(f"module 'shadowgt' has no attribute {name!r}")


__all__ = [
    "JobRequest",
    "RequestFieldError",
    "sun_table",
    "render",
    "RenderResult",
    "evaluate",
    "Evaluation",
    "EvaluationError",
    "ShadowgtError",
    "RenderError",
    "PovrayNotFound",
    "PovrayFailed",
    "PovrayTimeout",
    "PovrayOutputInvalid",
    "SceneRejected",
    "StorageError",
    "JobNotFound",
    "footage_times",
    "FootageError",
    "fit",
    "FitResult",
    "FitError",
]
