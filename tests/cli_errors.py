"""The one assertion the bad-input tests share: a failed command printed exactly one ``Error:`` line."""

from __future__ import annotations


def one_line_error(result, *needles: str, code: int = 1, forbidden: tuple[str, ...] = (),
                   stream: str = "stderr") -> str:
    """The single ``Error:`` line of ``result`` (a ``CliRunner`` result) that exited ``code`` without a
    traceback; it holds every needle and none of ``forbidden`` (Python reprs). ``stream``: where to
    look for it (``stderr``, or ``output`` for both streams)."""
    assert result.exit_code == code, result.output + repr(result.exception)
    assert result.exception is None or isinstance(result.exception, SystemExit), repr(result.exception)
    assert "Traceback" not in result.output
    lines = [ln for ln in getattr(result, stream).splitlines() if ln.startswith("Error:")]
    assert len(lines) == 1, result.output
    for n in needles:
        assert n in lines[0], lines[0]
    for text in forbidden:
        assert text not in lines[0], lines[0]
    return lines[0]
