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

from typing import TYPE_CHECKING

# The exceptions cost nothing to import; everything else loads on first use (module __getattr__
# below), so `import shadowgt`, and every command line start, pays only for what it touches:
# pydantic, pandas, pvlib and PIL are most of a second.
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

if TYPE_CHECKING:
    from shadowgt.api import Evaluation, RenderResult, evaluate, render, sun_table
    from shadowgt.evaluation import EvaluationError
    from shadowgt.fit import FitResult
    from shadowgt.footage.probe import footage_times
    from shadowgt.request import JobRequest, RequestFieldError

__version__ = "0.2.0"

_LAZY = {
    "JobRequest": "shadowgt.request",
    "RequestFieldError": "shadowgt.request",
    "sun_table": "shadowgt.api",
    "render": "shadowgt.api",
    "RenderResult": "shadowgt.api",
    "evaluate": "shadowgt.api",
    "Evaluation": "shadowgt.api",
    "EvaluationError": "shadowgt.evaluation",
    "footage_times": "shadowgt.footage.probe",
    "fit": "shadowgt.fit",
    "FitResult": "shadowgt.fit",
}
"""Public name → the module that defines it, imported when the name is first read."""


def __getattr__(name: str):
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'shadowgt' has no attribute {name!r}")
    import importlib

    if name == "fit":
        # shadowgt.fit is the fit package, itself callable as the fit function (shadowgt.fit.fit), so
        # that shadowgt.fit(...) and its modules (shadowgt.fit.labels, ...) are both at hand.
        return importlib.import_module("shadowgt.fit")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # the next read is an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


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
