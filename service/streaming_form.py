"""A multipart/form-data upload read as it arrives: its file part streamed to disk, never held in memory.

FastAPI's ``UploadFile`` spools a part in memory (1 MiB) and then in the system's temporary folder
(often a RAM disk in a container) before the route sees it. A footage upload may be gigabytes:
:class:`StreamedForm` feeds the body, chunk by chunk, to python-multipart's parser and writes the
file part's bytes straight into a file in the data directory (in a thread, a MiB at a time), keeping
only the small text fields. Its errors are FastAPI's 422 shape (``loc`` ``["body", field]``).
"""

from __future__ import annotations

from pathlib import Path

import anyio
from fastapi import HTTPException, Request
from python_multipart.multipart import MultipartParser, parse_options_header

from shadowgt.quota import writing

FLUSH_BYTES = 1 << 20
"""File bytes gathered before they are written (in a thread)."""


def invalid(field: str, msg: str, code: int = 422) -> HTTPException:
    return HTTPException(status_code=code, detail=[{"type": "value_error", "loc": ["body", field], "msg": msg}])


class StreamedForm:
    """Read a multipart body whose one file part is ``file_field``, streaming that part into ``dest``.

    Parameters
    ----------
    file_field : str
        The file part's name (``file``).
    dest : pathlib.Path
        Where its bytes go (created).
    fields : set of str
        The text fields it may carry besides; any other part is refused (422 naming it).
    max_file_bytes : int
        A larger file is a 413 naming ``file_field`` (the body guard refuses a larger body first).
    max_field_bytes : int
        A longer text field is a 422 naming it.
    """

    def __init__(self, file_field: str, dest: Path, fields: set[str], max_file_bytes: int,
                 max_field_bytes: int = 1024, max_parts: int = 16):
        self.file_field, self.dest, self.allowed = file_field, Path(dest), set(fields)
        self.max_file_bytes, self.max_field_bytes, self.max_parts = max_file_bytes, max_field_bytes, max_parts
        self.fields: dict[str, str] = {}
        self.filename: str | None = None
        self.file_bytes = 0
        self._parts = 0
        self._name: str | None = None
        self._header = b""
        self._value = b""
        self._headers: dict[bytes, bytes] = {}
        self._field = bytearray()
        self._pending: list[bytes] = []
        self._pending_bytes = 0
        self._error: HTTPException | None = None
        self._file_seen = False
        self._ended = False

    # -- parser callbacks (synchronous, inside parser.write) ---------------------------------

    def _fail(self, e: HTTPException) -> None:
        if self._error is None:
            self._error = e

    def _part_begin(self) -> None:
        self._parts += 1
        self._headers, self._name = {}, None
        self._field = bytearray()
        if self._parts > self.max_parts:
            self._fail(invalid(self.file_field, f"the form has more than {self.max_parts} parts"))

    def _header_field(self, data: bytes, start: int, end: int) -> None:
        self._header += data[start:end]

    def _header_value(self, data: bytes, start: int, end: int) -> None:
        self._value += data[start:end]

    def _header_end(self) -> None:
        self._headers[self._header.lower()] = self._value
        self._header, self._value = b"", b""

    def _headers_finished(self) -> None:
        _, options = parse_options_header(self._headers.get(b"content-disposition", b""))
        name = options.get(b"name", b"").decode("latin-1")
        self._name = name
        if name == self.file_field:
            if self._file_seen:
                self._fail(invalid(name, "given twice: send one file"))
            self._file_seen = True
            self.filename = options.get(b"filename", b"").decode("utf-8", "replace")[:255] or None
        elif name not in self.allowed:
            shown = name[:60] or "(a part without a name)"
            self._fail(invalid(name or "(unnamed)", f"{shown}: no such field; the form takes {self.file_field} "
                                                     f"and {', '.join(sorted(self.allowed))}"))
        elif name in self.fields:
            self._fail(invalid(name, "given more than once: this field takes a single value"))

    def _part_data(self, data: bytes, start: int, end: int) -> None:
        if self._error is not None:
            return
        if self._name == self.file_field:
            self.file_bytes += end - start
            if self.file_bytes > self.max_file_bytes:
                self._fail(invalid(self.file_field, f"the file is over the limit of {self.max_file_bytes} bytes "
                                                    "(max_footage_bytes)", 413))
                return
            self._pending.append(data[start:end])
            self._pending_bytes += end - start
        else:
            self._field += data[start:end]
            if len(self._field) > self.max_field_bytes:
                self._fail(invalid(self._name or "", f"longer than {self.max_field_bytes} bytes"))

    def _part_end(self) -> None:
        if self._name != self.file_field and self._name in self.allowed and self._error is None:
            try:
                self.fields[self._name] = self._field.decode("utf-8")
            except UnicodeDecodeError:
                self._fail(invalid(self._name, "is not UTF-8 text"))

    def _end(self) -> None:
        self._ended = True

    # -- reading ------------------------------------------------------------------------------

    async def read(self, request: Request) -> dict[str, str]:
        """Read the whole body; the text fields. The file is in ``dest`` (``file_bytes`` long).

        Raises
        ------
        HTTPException
            422 naming the field (not multipart, no file, an unknown or repeated field, a field too
            long), 413 for a file over ``max_file_bytes``.
        shadowgt.errors.InsufficientStorage
            The disk filled while the file was written (the API's 507).
        """
        kind, options = parse_options_header(request.headers.get("content-type", ""))
        boundary = options.get(b"boundary")
        if kind != b"multipart/form-data" or not boundary:
            raise invalid(self.file_field, f"required: send the footage as the {self.file_field} part of a "
                                           "multipart/form-data body")
        callbacks = {"on_part_begin": self._part_begin, "on_part_data": self._part_data, "on_part_end": self._part_end,
                     "on_header_field": self._header_field, "on_header_value": self._header_value,
                     "on_header_end": self._header_end, "on_headers_finished": self._headers_finished,
                     "on_end": self._end}
        try:
            parser = MultipartParser(boundary, callbacks)
        except Exception:  # python-multipart refuses a boundary it cannot use (too long)
            raise invalid(self.file_field, "the multipart boundary cannot be read") from None
        with writing("the footage"), open(self.dest, "wb") as out:
            async for chunk in request.stream():
                try:
                    parser.write(chunk)
                except Exception as e:  # python-multipart's errors for bytes that are not a form
                    raise invalid(self.file_field, f"the multipart body cannot be read ({type(e).__name__})") from None
                if self._error is not None:
                    raise self._error
                if self._pending_bytes >= FLUSH_BYTES:
                    await self._flush(out)
            try:
                parser.finalize()
            except Exception as e:
                raise invalid(self.file_field, f"the multipart body ends early ({type(e).__name__})") from None
            if self._error is not None:
                raise self._error
            if not self._ended:
                raise invalid(self.file_field, "the multipart body ends before its closing boundary (cut short?)")
            await self._flush(out)
        if not self._file_seen:
            raise invalid(self.file_field, f"required: the form has no {self.file_field} part")
        if self.file_bytes == 0:
            raise invalid(self.file_field, "the file is empty")
        return dict(self.fields)

    async def _flush(self, out) -> None:
        if not self._pending:
            return
        data = b"".join(self._pending)
        self._pending, self._pending_bytes = [], 0
        await anyio.to_thread.run_sync(out.write, data)
