"""``python -m service``: the HTTP API and the lab form, what ``shadowgt api`` and ``shadowgt up`` run.

::

    python -m service [--host H] [--port P]

Exit status 4 for an unknown ``SHADOWGT_*`` variable (``shadowgt.cli.EXIT_BAD_SETTINGS``).
"""

from __future__ import annotations

import argparse
import sys

from shadowgt.stack import add_api_options


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog="shadowgt api", description="the shadowgt HTTP API and the lab form")
    add_api_options(p)
    args = p.parse_args(argv)
    import uvicorn

    # The frame tables' clear-sky columns (GET /v1/jobs/{id}/frames, POST /v1/sun) need pvlib's
    # models, which shadowgt imports when first used: load them before the first request, not in it.
    import pvlib  # noqa: F401
    from service.app import create_app
    from shadowgt.cli import EXIT_BAD_SETTINGS
    from shadowgt.errors import SettingsError

    try:
        app = create_app()
    except SettingsError as e:
        # A misspelled SHADOWGT_* variable stops the API before it listens.
        print(f"shadowgt: {e}", file=sys.stderr)
        return EXIT_BAD_SETTINGS
    uvicorn.run(app, host=args.host, port=args.port, log_level="warning")
    return 0


if __name__ == "__main__":
    sys.exit(main())
