"""``video.json``: fieldsdk's own single-file, versioned document for one clip.

Every array is either a nested JSON list (``null`` = NaN; handy for hand-written files) or
a compact binary block ``{"dtype", "shape", "encoding": "base64", "data"}`` holding the
little-endian bytes. Writers use float32 blocks for observations (a 2,000-frame, 22-player
clip is ~30 MB) and float64 for cameras. ``fieldsdk schema video`` prints the JSON Schema.
"""

from __future__ import annotations

import base64
import json
from pathlib import Path
from typing import Any, Literal, Union

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, ValidationError

from ..data import Cameras, Observations, Sequence
from ..errors import InputError
from .atomic import atomic_path

FORMAT = "fieldsdk.video"
VERSION = 1
_DTYPES = {"float32": "<f4", "float64": "<f8", "bool": "|b1", "uint8": "|u1"}


class BinaryArray(BaseModel):
    """An n-d array as base64 of its little-endian bytes."""

    model_config = ConfigDict(extra="forbid")
    dtype: Literal["float32", "float64", "bool", "uint8"]
    shape: list[int] = Field(description="array shape, C order")
    encoding: Literal["base64"] = "base64"
    data: str


ArrayField = Union[BinaryArray, list[Any]]


class CamerasDoc(BaseModel):
    model_config = ConfigDict(extra="forbid")
    K: ArrayField = Field(description="(T, 3, 3) intrinsics, pixels")
    R: ArrayField = Field(description="(T, 3, 3) world-to-camera rotation")
    t: ArrayField = Field(description="(T, 3) world-to-camera translation, metres")
    dist: ArrayField = Field(description="(T, 2) radial distortion (k1, k2) on normalised coordinates")


class ObservationsDoc(BaseModel):
    model_config = ConfigDict(extra="forbid")
    boxes: ArrayField = Field(description="(T, N, 4) XYXY pixels, NaN/null where absent")
    keypoints_2d: ArrayField = Field(description="(T, N, 25, 2) BODY_25 pixels, NaN where missing")
    pose_3d: ArrayField = Field(description="(T, N, 25, 3) relative pose, metres, camera axes")
    joint_valid: ArrayField | None = Field(None, description="(T, N, 25) bool joint validity")


class GroundTruthDoc(BaseModel):
    model_config = ConfigDict(extra="forbid")
    joints_world: ArrayField = Field(description="(T, N, 25, 3) world metres, NaN where absent")


class VideoDocument(BaseModel):
    """The ``video.json`` document (version 1)."""

    model_config = ConfigDict(extra="forbid", title="fieldsdk video.json")
    format: Literal["fieldsdk.video"] = FORMAT
    version: Literal[1] = VERSION
    name: str
    fps: float = Field(50.0, gt=0)
    image_size: tuple[int, int] = Field((1920, 1080), description="(width, height) pixels")
    player_ids: list[str] | None = None
    cameras: CamerasDoc
    observations: ObservationsDoc
    ground_truth: GroundTruthDoc | None = None
    pitch_points: ArrayField | None = Field(None, description="(P, 3) world points on pitch markings")


def json_schema() -> dict[str, Any]:
    return VideoDocument.model_json_schema()


def encode(arr: np.ndarray, dtype: str = "float32") -> dict[str, Any]:
    a = np.ascontiguousarray(np.asarray(arr).astype(_DTYPES[dtype]))
    return {"dtype": dtype, "shape": list(a.shape), "encoding": "base64",
            "data": base64.b64encode(a.tobytes()).decode("ascii")}


def decode(value: ArrayField, field: str, dtype=np.float64) -> np.ndarray:
    if isinstance(value, BinaryArray):
        try:
            raw = base64.b64decode(value.data, validate=True)
        except ValueError as exc:
            raise InputError(f"invalid base64 data ({exc})", field=field) from None
        expected = int(np.prod(value.shape)) * np.dtype(_DTYPES[value.dtype]).itemsize
        if len(raw) != expected:
            raise InputError(f"{len(raw)} bytes of data for shape {value.shape} {value.dtype} "
                             f"(expected {expected})", field=field)
        return np.frombuffer(raw, dtype=_DTYPES[value.dtype]).reshape(value.shape).astype(dtype)
    try:
        return np.array(value, dtype=dtype if dtype is not bool else np.float64).astype(dtype)
    except (TypeError, ValueError) as exc:
        raise InputError(f"expected a rectangular numeric nested list ({exc})", field=field) from None


def _loc(err: dict[str, Any]) -> str:
    return ".".join(str(p) for p in err["loc"])


def read_video_json(path: Path) -> Sequence:
    """Load a ``video.json`` file into a :class:`~fieldsdk.data.Sequence`."""
    path = Path(path)
    if not path.is_file():
        raise InputError("no such file", file=str(path))
    text = path.read_text()
    try:
        raw = json.loads(text)
    except json.JSONDecodeError as exc:
        raise InputError(f"malformed JSON at line {exc.lineno}, column {exc.colno}: {exc.msg}",
                         file=str(path)) from None
    try:
        doc = VideoDocument.model_validate(raw)
    except ValidationError as exc:
        e = exc.errors()[0]
        raise InputError(f"{e['msg']} (and {len(exc.errors()) - 1} more)" if len(exc.errors()) > 1
                         else e["msg"], file=str(path), field=_loc(e)) from None
    try:
        o = doc.observations
        jv = None if o.joint_valid is None else decode(o.joint_valid, "observations.joint_valid", bool)
        obs = Observations(
            boxes=decode(o.boxes, "observations.boxes"),
            keypoints_2d=decode(o.keypoints_2d, "observations.keypoints_2d"),
            pose_3d=decode(o.pose_3d, "observations.pose_3d"), joint_valid=jv)
        c = doc.cameras
        cams = Cameras(K=decode(c.K, "cameras.K"), R=decode(c.R, "cameras.R"),
                       t=decode(c.t, "cameras.t"), dist=decode(c.dist, "cameras.dist"),
                       image_size=doc.image_size)
        gt = None if doc.ground_truth is None else decode(doc.ground_truth.joints_world,
                                                          "ground_truth.joints_world")
        pp = None if doc.pitch_points is None else decode(doc.pitch_points, "pitch_points")
        return Sequence(name=doc.name, fps=doc.fps, cameras=cams, observations=obs,
                        joints_world_gt=gt, pitch_points=pp, player_ids=doc.player_ids, source=str(path))
    except InputError as exc:
        raise exc.at(str(path)) from None


def sequence_to_document(seq: Sequence, *, binary: bool = True) -> dict[str, Any]:
    """The ``video.json`` document of ``seq`` as a JSON-ready dict."""

    def arr(a: np.ndarray, dtype: str = "float32"):
        if binary:
            return encode(a, dtype)
        a = np.asarray(a, dtype=np.float64 if dtype != "bool" else bool)
        return np.where(np.isnan(a), None, a).tolist() if a.dtype.kind == "f" else a.tolist()

    c, o = seq.cameras, seq.observations
    doc: dict[str, Any] = {
        "format": FORMAT, "version": VERSION, "name": seq.name, "fps": seq.fps,
        "image_size": list(c.image_size), "player_ids": seq.player_ids,
        "cameras": {k: arr(getattr(c, k), "float64") for k in ("K", "R", "t", "dist")},
        "observations": {"boxes": arr(o.boxes), "keypoints_2d": arr(o.keypoints_2d),
                         "pose_3d": arr(o.pose_3d), "joint_valid": arr(o.joint_valid, "bool")},
    }
    if seq.joints_world_gt is not None:
        doc["ground_truth"] = {"joints_world": arr(seq.joints_world_gt)}
    if seq.pitch_points is not None:
        doc["pitch_points"] = arr(seq.pitch_points)
    return doc


def write_video_json(seq: Sequence, path: Path, *, binary: bool = True) -> Path:
    """Write ``seq`` as ``video.json`` atomically."""
    path = Path(path)
    with atomic_path(path) as tmp:
        with open(tmp, "w") as fh:
            json.dump(sequence_to_document(seq, binary=binary), fh, separators=(",", ":"))
    return path
