"""Passwords in storage URLs never reach a file, a database attribute, a pickle or the console.

rl_zoo3 writes the command line to ``command.txt`` and to the Optuna study's ``command``
attribute, dumps its arguments (the ``--storage`` URL) to ``args.yml``, pickles the study (and
its storage) into its report and prints the URL in a warning. So the CLI takes the password
out of a ``postgresql://user:PASSWORD@host/db`` URL as soon as it starts: the URL goes on
without it and the password travels in ``PGPASSWORD``, which libpq (psycopg) reads, and the
process's own argv is redacted. For other databases, give the password by the driver's own
means (an option file, an env variable) rather than in the URL; any URL password left in the
arguments is still redacted from what the CLI writes itself.
"""

from __future__ import annotations

import os
import re
import sys
from urllib.parse import unquote

_URL_PASSWORD = re.compile(r"(?P<head>\b[A-Za-z][\w+.-]*://[^/\s:@]*):(?P<password>[^@\s/]*)@")
_POSTGRES = re.compile(r"^postgres(ql)?(\+\w+)?://", re.IGNORECASE)
REDACTED = "***"


def redact(text: str) -> str:
    """``text`` with the password of every ``scheme://user:password@`` URL replaced by ``***``."""
    return _URL_PASSWORD.sub(lambda m: f"{m['head']}:{REDACTED}@", text)


def hide_storage_passwords(argv: list[str]) -> list[str]:
    """``argv`` with the passwords of PostgreSQL URLs moved to ``PGPASSWORD`` (and ``sys.argv`` /
    ``sys.orig_argv`` redacted, as the zoo copies them into files). Two different passwords in one
    command, or one that differs from a ``PGPASSWORD`` already set, are refused."""
    out = []
    for item in argv:
        m = _URL_PASSWORD.search(item)
        if m and _POSTGRES.match(item[m.start():]):
            password = unquote(m["password"])  # as SQLAlchemy decodes a URL's password
            current = os.environ.get("PGPASSWORD")
            if current is not None and current != password:
                raise SystemExit("--storage: the URL's password differs from PGPASSWORD; give it in one place")
            os.environ["PGPASSWORD"] = password
            item = item[: m.start()] + m["head"] + "@" + item[m.end():]
        out.append(item)
    sys.argv = [redact(a) for a in sys.argv]
    if hasattr(sys, "orig_argv"):
        sys.orig_argv = [redact(a) for a in sys.orig_argv]
    return out
