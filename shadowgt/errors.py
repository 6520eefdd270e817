"""shadowgt's exceptions, in one place.

::

    ShadowgtError
    ├── RenderError                 a frame could not be rendered
    │   ├── PovrayNotFound          the POV-Ray binary is missing
    │   ├── PovrayFailed            POV-Ray exited non-zero (its stderr is kept)
    │   ├── PovrayTimeout           POV-Ray ran past its time limit and was killed
    │   ├── PovrayOutputInvalid     POV-Ray's output image is missing or malformed
    │   ├── SceneRejected           scene text outside the templates' vocabulary (never run)
    │   └── SandboxUnavailable      the POV-Ray sandbox (bubblewrap) cannot run here
    ├── RenderCanceled              the job was canceled while its frames rendered
    ├── StorageError                a job's files could not be written or read
    │   └── InsufficientStorage     the key's byte quota or the disk's free space refuses a write (507)
    ├── BoundedProcessError         a bounded child process (shadowgt.bounded) reached a bound or died
    │   ├── BoundedTimeout          it ran past its wall-clock limit and was killed
    │   ├── BoundedCpuExceeded      it used up its CPU seconds (RLIMIT_CPU)
    │   ├── BoundedMemoryExceeded   an allocation failed at its address-space limit (RLIMIT_AS)
    │   └── BoundedProcessDied      it died by a signal, or exited without an answer
    ├── SettingsError               an unknown SHADOWGT_* environment variable (a typo)
    ├── JobNotFound                 no job has that id (for this caller)
    ├── FootageError                footage (a video, stills) or its options cannot be used; names the field
    └── FitError                    a fit's input (labels, free parameters, limits) cannot be used; names the field

Request validation errors are pydantic's ``ValidationError``; checks that span
fields raise :class:`shadowgt.request.RequestFieldError`, which names the field.
"""

from __future__ import annotations


class ShadowgtError(Exception):
    """Base of every shadowgt error."""


class RenderError(ShadowgtError):
    """A frame (or a batch of frames) could not be rendered."""


class PovrayNotFound(RenderError):
    """The POV-Ray binary (``SHADOWGT_POVRAY``) is not on this machine."""


class PovrayFailed(RenderError):
    """POV-Ray exited non-zero; ``returncode`` and the tail of its stderr are kept."""

    def __init__(self, returncode: int, stderr_tail: str):
        super().__init__(f"POV-Ray exited with status {returncode}: {stderr_tail.strip()[-2000:]}")
        self.returncode = returncode
        self.stderr_tail = stderr_tail


class PovrayTimeout(RenderError):
    """POV-Ray ran past ``timeout_s`` seconds and was killed with its process group."""

    def __init__(self, timeout_s: float):
        super().__init__(f"POV-Ray ran past its {timeout_s:g} s limit and was killed")
        self.timeout_s = timeout_s


class PovrayOutputInvalid(RenderError):
    """POV-Ray's output image is missing, truncated or of the wrong size."""


class SceneRejected(RenderError):
    """Scene text outside the templates' vocabulary: refused before POV-Ray runs."""


class SandboxUnavailable(RenderError):
    """``SHADOWGT_SANDBOX=bwrap`` but bubblewrap is missing or cannot run here."""


class RenderCanceled(ShadowgtError):
    """The job was canceled: POV-Ray was killed, no further frame is rendered (not a render failure)."""


class StorageError(ShadowgtError):
    """A job's files could not be written or read (the data directory is full, gone or read-only)."""


class InsufficientStorage(StorageError):
    """Storing this would pass the key's byte quota or leave the data directory nearly full.

    ``loc`` names what refuses, in the API's terms: ``"quota_bytes_per_key"`` or ``"data_dir"``
    (the API answers 507 with ``loc: [loc]``).
    """

    def __init__(self, loc: str, msg: str):
        super().__init__(msg)
        self.loc, self.msg = loc, msg

    def __reduce__(self):
        return type(self), (self.loc, self.msg)


class BoundedProcessError(ShadowgtError):
    """A child process run by :func:`shadowgt.bounded.run_bounded` reached a bound or died.

    ``what`` is what the child did (``"parsing the mesh"``), ``limit`` the bound reached (seconds or
    bytes; None when it died otherwise)."""

    def __init__(self, what: str, msg: str, limit: float | None = None):
        super().__init__(f"{what} {msg}")
        self.what, self.limit = what, limit

    def __reduce__(self):
        return _rebuild_bounded, (type(self), self.args, self.what, self.limit)


def _rebuild_bounded(cls, args, what, limit):
    e = Exception.__new__(cls)
    Exception.__init__(e, *args)
    e.what, e.limit = what, limit
    return e


class BoundedTimeout(BoundedProcessError):
    """The child ran past ``timeout_s`` seconds of wall-clock time and was killed."""

    def __init__(self, what: str, timeout_s: float):
        super().__init__(what, f"ran past its {timeout_s:g} s time limit and was stopped", timeout_s)


class BoundedCpuExceeded(BoundedProcessError):
    """The child used its ``cpu_s`` CPU seconds (``RLIMIT_CPU``) and was killed."""

    def __init__(self, what: str, cpu_s: float):
        super().__init__(what, f"used up its {cpu_s:g} s of CPU time and was stopped", cpu_s)


class BoundedMemoryExceeded(BoundedProcessError):
    """An allocation in the child failed at its ``memory_bytes`` address-space limit (``RLIMIT_AS``)."""

    def __init__(self, what: str, memory_bytes: int):
        super().__init__(what, f"needed more than its {memory_bytes} bytes of memory and was stopped", memory_bytes)


class BoundedProcessDied(BoundedProcessError):
    """The child died by a signal or exited without an answer; ``msg`` says how."""

    def __init__(self, what: str, msg: str):
        super().__init__(what, msg)


class SettingsError(ShadowgtError):
    """The environment names a ``SHADOWGT_*`` variable no setting reads; the message names the closest one."""


class JobNotFound(ShadowgtError):
    """No job (or preview) has that id, or it belongs to another API key."""


class FootageError(ShadowgtError, ValueError):
    """Footage that cannot be used, or a bad option for it; ``field`` names the input at fault.

    ``field`` is one of ``"file"`` (the video, zip or folder: corrupt, truncated, an unknown
    container, mixed still sizes, ...), ``"start"``, ``"speedup"``, ``"interval_s"`` or
    ``"timezone"``, as the footage upload's form fields are named; ``msg`` says what is wrong and
    what to do. A still in a zip or folder is named in ``msg``. ``loc`` is ``(field,)``, the shape
    of the API's error locations.
    """

    def __init__(self, field: str, msg: str):
        super().__init__(f"{field}: {msg}")
        self.field = field
        self.msg = msg
        self.loc = (field,)

    def __reduce__(self):
        # Raised in a bounded subprocess and re-raised in the API: pickle (field, msg), not args.
        return (type(self), (self.field, self.msg))


class FitError(ShadowgtError, ValueError):
    """A fit (:func:`shadowgt.fit`) that cannot run as asked; ``loc`` names the input at fault.

    ``loc`` is a path in the fit's body (``POST /v1/fits``): ``("labels", 3, "mask")``,
    ``("free", "camera.rotation_deg.yaw")``, ``("holdout", 0)``, ``("max_renders",)``; ``msg`` says
    what is wrong and what to do.
    """

    def __init__(self, loc: tuple, msg: str):
        super().__init__(f"{'.'.join(map(str, loc))}: {msg}" if loc else msg)
        self.loc = tuple(loc)
        self.msg = msg

    def __reduce__(self):
        # Raised in a bounded subprocess and re-raised in the API: pickle (loc, msg), not args.
        return (type(self), (self.loc, self.msg))


__all__ = [
    "ShadowgtError",
    "RenderError",
    "PovrayNotFound",
    "PovrayFailed",
    "PovrayTimeout",
    "PovrayOutputInvalid",
    "SceneRejected",
    "SandboxUnavailable",
    "RenderCanceled",
    "StorageError",
    "InsufficientStorage",
    "BoundedProcessError",
    "BoundedTimeout",
    "BoundedCpuExceeded",
    "BoundedMemoryExceeded",
    "BoundedProcessDied",
    "SettingsError",
    "JobNotFound",
    "FootageError",
    "FitError",
]
