"""Errors fieldsdk raises. Every message says where (file, field, frame, player) and what was expected."""

from __future__ import annotations


def refused_value(value: object) -> str:
    """``", got VALUE"`` for a scalar a setting's check refused (numbers as written, short text quoted,
    nothing for other values: no Python reprs in a message)."""
    if isinstance(value, (int, float)) and not isinstance(value, bool):
        return f", got {value:g}"
    if isinstance(value, str) and len(value) <= 40:
        return f", got '{value}'"
    return ""


def setting_location(loc, skip=()) -> str:
    """A pydantic error's ``loc`` as the user writes it: ``frames[3].boxes`` (parts in ``skip`` left out)."""
    out = ""
    for part in loc:
        if part in skip:
            continue
        out += f"[{part}]" if isinstance(part, int) else (f".{part}" if out else str(part))
    return out


def setting_message(error: dict) -> str:
    """A pydantic error's message without the ``Value error, `` / ``Assertion failed, `` pydantic puts first."""
    msg = str(error["msg"])
    for prefix in ("Value error, ", "Assertion failed, "):
        msg = msg.removeprefix(prefix)
    return msg


class FieldsdkError(Exception):
    """Base class of every error fieldsdk raises on purpose."""


class InputError(FieldsdkError):
    """Bad input data: names the file, field, frame and player where known.

    Deliberately not a ``ValueError``: pydantic would rewrap it and lose the location.
    """

    def __init__(
        self,
        message: str,
        *,
        file: str | None = None,
        field: str | None = None,
        frame: int | None = None,
        player: int | None = None,
    ) -> None:
        self.file, self.field, self.frame, self.player = file, field, frame, player
        self.detail = message
        super().__init__(self._format())

    def _format(self) -> str:
        where = []
        if self.file is not None:
            where.append(str(self.file))
        if self.field is not None:
            where.append(f"field '{self.field}'")
        if self.frame is not None:
            where.append(f"frame {self.frame}")
        if self.player is not None:
            where.append(f"player {self.player}")
        return (": ".join([", ".join(where), self.detail]) if where else self.detail)

    def __reduce__(self):
        # keep the location when the error crosses a process boundary (data-loader workers)
        return (_rebuild_input_error, (self.detail, self.file, self.field, self.frame, self.player))

    def at(self, file: str | None = None, **kw) -> "InputError":
        """A copy of this error located in ``file`` (and any other missing location fields)."""
        return InputError(
            self.detail,
            file=self.file or file,
            field=self.field or kw.get("field"),
            frame=self.frame if self.frame is not None else kw.get("frame"),
            player=self.player if self.player is not None else kw.get("player"),
        )


def _rebuild_input_error(detail, file, field, frame, player) -> InputError:
    return InputError(detail, file=file, field=field, frame=frame, player=player)


class PluginError(FieldsdkError):
    """Unknown, duplicate or malformed plugin."""


class WeightsError(FieldsdkError):
    """A weights file that is missing, corrupted, or does not match the model."""


class BadValueWarning(UserWarning):
    """Bad values in some player-frames' observations: those player-frames were marked invalid.

    The message counts them and names the first (file, field, frame, player); ``code`` is the
    :class:`~fieldsdk.core.validity.Invalid` reason (an int), where known.
    """

    def __init__(self, message: str, code: int | None = None) -> None:
        super().__init__(message)
        self.code = code


class FarSideCameraWarning(UserWarning):
    """A camera centre lies on the far side of the pitch (world y > 0). fieldsdk's y axis points away
    from the main camera, so a main camera sits at y < 0: an axis of the calibration may run the other
    way (a template measured from the other goal, a transposed rotation). A reverse-angle camera on
    the far side is where it should be."""


class ObservationsWarning(UserWarning):
    """Something about a clip's observations as a whole that the user should know (the subclasses
    say what). ``code`` names the reason, so a streamed clip warns once per reason."""

    code = "observations"


class ZeroKeypointsWarning(ObservationsWarning):
    """2D keypoints at exactly (0, 0) were read as missing (an undetected joint, as OpenPose-style
    detectors write one)."""

    code = "zero-keypoints"


class PoseAxesWarning(ObservationsWarning):
    """Most relative 3D poses of a clip stand along another axis than camera ``-y``: the head below
    the feet (a y-up lifter) or along ``z`` (world axes, z up); fieldsdk reads camera axes, y down."""

    code = "pose-axes"


class KeypointsOutsideBoxWarning(ObservationsWarning):
    """In most player-frames of a clip the 2D keypoints lie outside the player's box: the two are
    not in the same pixels (normalised keypoints, another resolution, boxes as x, y, w, h, ...)."""

    code = "keypoints-outside-box"


class InitializerMismatchWarning(UserWarning):
    """A residual refiner runs on another initializer than the one its weights were trained on.

    The learned residual corrects that initializer's typical errors; on another one's it may
    make things worse (e.g. the shipped ``tcn`` after ``contact-aware``).
    """


class SlowModeWarning(UserWarning):
    """A match-length sequence runs through the accuracy-first default (the exact windows and the
    mirror pass): correct, but several times slower than the fast mode (``-R windowing=full``)."""


# -- numpy files: fieldsdk reads them with allow_pickle=False and never loads pickles; numpy's
# own message for an object array suggests loading it "unsafely", which fieldsdk never repeats
#: what fieldsdk says about an array of Python objects
PICKLE_MESSAGE = ("holds Python objects (a pickled object array), not numbers; fieldsdk never "
                  "loads pickles: save a numeric array (e.g. float32/float64) instead")


def is_pickle_error(exc: BaseException) -> bool:
    """True for numpy's refusal to load an object array (``allow_pickle=False``)."""
    return isinstance(exc, ValueError) and "allow_pickle" in str(exc)


def load_error_message(exc: BaseException, what: str) -> str:
    """``"not a readable {what} (...)"``; :data:`PICKLE_MESSAGE` for an object array."""
    if is_pickle_error(exc):
        if "Object arrays" in str(exc):
            return PICKLE_MESSAGE
        # numpy takes a file that is neither .npy nor .npz for a pickle
        return f"not a readable {what}: neither .npy nor .npz data (a pickle? fieldsdk never loads pickles)"
    if type(exc).__name__ in ("TokenError", "SyntaxError") or "header" in str(exc).lower():
        # numpy parses the .npy header as a Python literal: a damaged header fails as a tokenizer error
        return f"not a readable {what}: its header is damaged (the file is corrupt or not written by numpy)"
    return f"not a readable {what} ({type(exc).__name__}: {exc})"
