"""The benchmarks' shared command-line pieces."""
from __future__ import annotations


def pick(ap, option: str, value: str, allowed, what: str) -> list:
    """The comma-separated names in ``value`` (given as ``option``), each one of ``allowed``; an
    unknown one ends the script through ``ap.error``, naming it and what is allowed."""
    names = [n for n in value.split(",") if n]
    bad = [n for n in names if n not in allowed]
    if bad:
        ap.error(f"{option}: unknown {what} {bad[0]!r}; choose from {', '.join(allowed)}")
    return names
