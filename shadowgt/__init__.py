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
    └── JobNotFound

References
----------
.. [1] Isaza, C., Salas, J. and Raducanu, B. (2013). Rendering ground truth
   data sets to detect shadows cast by static objects in outdoors.
   Multimedia Tools and Applications.
"""

from shadowgt.api import Evaluation, RenderResult, evaluate, render, sun_table
from shadowgt.errors import (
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
]
