"""Refiner weights as safetensors: tensors + everything needed to use them, in the metadata.

The metadata (safetensors' ``__metadata__``, strings only) holds JSON under these keys:

* ``format`` — ``"fieldsdk-refiner/1"``;
* ``spec`` — the :class:`~fieldsdk.refiners.model.ModelSpec`: architecture and its arguments,
  mode (residual/direct), initializer, window/stride, feature-group switches, feature
  statistics (training split only) and target statistics;
* ``training`` — the training config, the data set it saw, the epoch chosen;
* ``metrics`` — validation metrics of the chosen epoch;
* ``tensors_sha256`` — a digest of every tensor's name, dtype, shape and bytes, checked on load.

Tensors may be stored as float16 (``dtype="float16"``); they are cast to float32 on load.
Nothing is ever unpickled. Any problem on load raises :class:`~fieldsdk.core.errors.WeightsError`
naming the file and what is wrong.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import re
from pathlib import Path
from typing import Any

import torch
from pydantic import ValidationError

from fieldsdk.core.errors import WeightsError, refused_value, setting_location, setting_message
from fieldsdk.io.atomic import atomic_path
from fieldsdk.io.result_checks import sniff_file
from fieldsdk.refiners.model import ModelSpec, RefinerModel
from safetensors import SafetensorError
from safetensors.torch import load_file, safe_open
from safetensors.torch import save_file

FORMAT = "fieldsdk-refiner/1"
WEIGHTS_DIR = Path(__file__).parent / "shipped"


def _digest(tensors: dict[str, torch.Tensor]) -> str:
    h = hashlib.sha256()
    for name in sorted(tensors):
        t = tensors[name].contiguous()
        h.update(f"{name}|{t.dtype}|{tuple(t.shape)}|".encode())
        h.update(t.reshape(-1).view(torch.uint8).numpy().tobytes() if t.numel() else b"")
    return h.hexdigest()


def file_digest(path: str | Path) -> str:
    """SHA-256 of a file's bytes (a weights file's identity in the metadata of what was made from it)."""
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def save_tensors(path: str | Path, tensors: dict[str, torch.Tensor], metadata: dict[str, Any]) -> Path:
    """Write ``tensors`` with JSON ``metadata`` (+ a digest) atomically to ``path``."""
    path = Path(path)
    tensors = {k: v.detach().cpu().contiguous() for k, v in tensors.items()}
    meta = {k: json.dumps(v) for k, v in metadata.items()}
    meta["tensors_sha256"] = _digest(tensors)
    with atomic_path(path) as tmp:                   # makes the directory (naming a file in the way)
        try:
            save_file(tensors, str(tmp), metadata=meta)
        except SafetensorError as exc:
            raise _as_os_error(exc) from exc
    return path


def _as_os_error(exc: SafetensorError) -> Exception:
    """safetensors reports a failed write (a full disk: 'I/O error: No space left on device (os error
    28)') as a SafetensorError: the system error it carries, so that it is said as one (naming the file),
    not as a traceback; any other SafetensorError as it is."""
    m = re.search(r"\(os error (\d+)\)", str(exc))
    if m is None:
        return exc
    code = int(m.group(1))
    return OSError(code, os.strerror(code))


def _what_it_is(path: Path, exc: Exception) -> str:
    """Why a file is no safetensors file, said for the files people mistake for weights."""
    kind = sniff_file(path)
    try:
        with open(path, "rb") as fh:
            zipped = fh.read(4) == b"PK\x03\x04"
    except OSError:
        zipped = False
    if kind == "a pickle" or zipped:
        return (f"it is {'a zip archive, as torch.save writes' if zipped else 'a pickle'}: fieldsdk never "
                "unpickles; convert the state dict once with safetensors.torch.save_file")
    return f"{kind}: {exc}"


def load_tensors(path: str | Path) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """Tensors and decoded metadata of a file written by :func:`save_tensors` (digest checked)."""
    if str(path).strip() in ("", "."):
        raise WeightsError("no weights file given (an empty path); expected a .safetensors file")
    path = Path(path)
    if path.is_dir():
        raise WeightsError(f"{path}: is a directory; expected a .safetensors weights file")
    if not path.is_file():
        raise WeightsError(f"{path}: no such weights file")
    try:
        with safe_open(str(path), framework="pt") as f:
            raw_meta = f.metadata() or {}
        tensors = load_file(str(path))
    except (SafetensorError, OSError, ValueError, RuntimeError) as exc:
        raise WeightsError(f"{path}: not a readable safetensors file ({_what_it_is(path, exc)})") from None
    try:
        meta = {k: (v if k == "tensors_sha256" else json.loads(v)) for k, v in raw_meta.items()}
    except json.JSONDecodeError as exc:
        raise WeightsError(f"{path}: metadata is not valid JSON ({exc})") from None
    want = meta.get("tensors_sha256")
    if want is None:
        raise WeightsError(f"{path}: metadata has no 'tensors_sha256'; not a fieldsdk file")
    if _digest(tensors) != want:
        raise WeightsError(f"{path}: tensor data does not match its recorded digest (file corrupted)")
    return tensors, meta


def save_model(path: str | Path, model: RefinerModel, *, dtype: str = "float32",
               training: dict[str, Any] | None = None, metrics: dict[str, Any] | None = None) -> Path:
    """Save a :class:`RefinerModel` (tensors in ``dtype``: float32 or float16)."""
    dt = {"float32": torch.float32, "float16": torch.float16}[dtype]
    tensors = {k: v.to(dt) if v.is_floating_point() else v for k, v in model.net.state_dict().items()}
    for k, v in model.net.state_dict().items():
        if v.is_floating_point():
            over = torch.isinf(tensors[k]) & torch.isfinite(v)
            if over.any():
                big = float(v[over].abs().max())
                raise WeightsError(f"tensor '{k}' holds {big:g}, beyond what {dtype} can store "
                                   f"(at most {torch.finfo(dt).max:g}): stored as {dtype} it would become inf; "
                                   "store the weights as float32 (--dtype float32)")
    meta = {"format": FORMAT, "spec": model.spec.model_dump(mode="json"),
            "training": training if training is not None else model.metadata.get("training", {}),
            "metrics": metrics if metrics is not None else model.metadata.get("metrics", {})}
    if "adaptation" in model.metadata:         # adapted weights stay adapted weights (what from, on what)
        meta["adaptation"] = model.metadata["adaptation"]
    return save_tensors(path, tensors, meta)


def load_model(path: str | Path, arch: str | None = None) -> RefinerModel:
    """Load a :class:`RefinerModel`; ``arch`` (when given) must match the file's architecture."""
    path = Path(path)
    tensors, meta = load_tensors(path)
    if meta.get("format") != FORMAT:
        if "param_groups" in meta and "state" in meta:       # trainer.py's last.safetensors
            raise WeightsError(f"{path}: a `fieldsdk train` checkpoint (network and optimizer state, for "
                               f"--resume), not refiner weights; the trained model is "
                               f"{path.parent / 'model.safetensors'}")
        raise WeightsError(f"{path}: format {meta.get('format')!r}, expected {FORMAT!r}")
    if not isinstance(meta.get("spec"), dict):
        raise WeightsError(f"{path}: metadata has no model spec ('spec', a JSON object)")
    try:
        spec = ModelSpec.model_validate(meta["spec"])
    except ValidationError as exc:
        e = exc.errors()[0]
        where = setting_location(("spec", *e["loc"]))
        got = "" if e["type"] in ("missing", "extra_forbidden") or not e["loc"] else refused_value(e.get("input"))
        raise WeightsError(f"{path}: invalid model spec in metadata: field '{where}': {setting_message(e)}{got}") from None
    if arch is not None and spec.arch != arch:
        raise WeightsError(f"{path}: holds a '{spec.arch}' refiner, expected '{arch}'")
    if len(spec.feature_stats.mean) != spec.features.size or len(spec.feature_stats.std) != spec.features.size:
        raise WeightsError(f"{path}: feature statistics have {len(spec.feature_stats.mean)} columns, "
                           f"the enabled feature groups {spec.features.size}")
    _check_statistics(path, spec)
    try:
        model = RefinerModel.create(spec)
    except (TypeError, ValueError) as exc:
        raise WeightsError(f"{path}: cannot build the '{spec.arch}' network from its spec ({exc})") from None
    own = model.net.state_dict()
    missing = sorted(set(own) - set(tensors))
    extra = sorted(set(tensors) - set(own))
    if missing or extra:
        raise WeightsError(f"{path}: tensors do not match the '{spec.arch}' network "
                           f"(missing: {missing[:3]}, unexpected: {extra[:3]})")
    for k, v in own.items():
        if tuple(tensors[k].shape) != tuple(v.shape):
            raise WeightsError(f"{path}: tensor '{k}' has shape {tuple(tensors[k].shape)}, "
                               f"the network expects {tuple(v.shape)}")
    for k in own:
        t = tensors[k]
        if t.is_floating_point():
            bad = ~torch.isfinite(t)
            if bad.any():
                first = t.reshape(-1)[bad.reshape(-1)][0].item()
                raise WeightsError(f"{path}: tensor '{k}' holds {int(bad.sum())} non-finite value(s) "
                                   f"({first}) of {t.numel()}; expected finite numbers: the weights are damaged "
                                   "(a diverged training run?)")
    model.net.load_state_dict({k: tensors[k].to(own[k].dtype) for k in own})
    model.net.eval()
    model.metadata = {"training": meta.get("training", {}), "metrics": meta.get("metrics", {}),
                      "path": str(path)}
    if "adaptation" in meta:                   # adapted weights: what they were adapted from and on
        model.metadata["adaptation"] = meta["adaptation"]
    return model


#: the largest target mean and standard deviation (metres, camera axes) weights may hold, per mode: a root
#: residual of 100 m, or (direct mode: the root itself) a camera distance of 1 km, is no training split's
MAX_TARGET_M = {"residual": 100.0, "direct": 1000.0}


def _check_statistics(path: Path, spec: ModelSpec) -> None:
    """The standardisation statistics of ``spec`` are usable: every mean finite, every std finite and > 0,
    the target's within :data:`MAX_TARGET_M`. Otherwise a :class:`WeightsError` names the field."""
    fs, ts = spec.feature_stats, spec.target_stats
    if not (math.isfinite(fs.clip) and fs.clip > 0):
        raise WeightsError(f"{path}: field 'spec.feature_stats.clip': expected a finite number > 0, got {fs.clip:g}")
    if len(ts.mean) != 3 or len(ts.std) != 3:
        raise WeightsError(f"{path}: field 'spec.target_stats': expected 3 means and 3 stds (x, y, z), got "
                           f"{len(ts.mean)} and {len(ts.std)}")
    top = MAX_TARGET_M[spec.mode]
    for name, values, ok, expected in (
            ("feature_stats.mean", fs.mean, math.isfinite, "finite"),
            ("feature_stats.std", fs.std, lambda v: math.isfinite(v) and v > 0, "finite and > 0"),
            ("target_stats.mean", ts.mean, lambda v: math.isfinite(v) and abs(v) < top,
             f"finite and within +-{top:g} m in {spec.mode} mode"),
            ("target_stats.std", ts.std, lambda v: math.isfinite(v) and 0 < v < top,
             f"finite, > 0 and below {top:g} m in {spec.mode} mode")):
        bad = next((i for i, v in enumerate(values) if not ok(v)), None)
        if bad is not None:
            which = "xyz"[bad] if name.startswith("target") else f"column {bad}"
            raise WeightsError(f"{path}: field 'spec.{name}': {which} is {values[bad]:g}; expected {expected}; "
                               "the weights are damaged or were not made by fieldsdk")


def default_weights_path(arch: str, variant: str | None = None) -> Path:
    """The shipped weights of ``arch``: ``shipped/{arch}.safetensors``, or ``{arch}_{variant}`` by name."""
    return WEIGHTS_DIR / (f"{arch}.safetensors" if not variant else f"{arch}_{variant}.safetensors")


def shipped_variants(arch: str) -> list[str]:
    """Names of the extra shipped weights of ``arch`` (``shipped/{arch}_{name}.safetensors``)."""
    return sorted(p.stem[len(arch) + 1:] for p in WEIGHTS_DIR.glob(f"{arch}_*.safetensors"))


def convert_weights(src: str | Path, dst: str | Path, dtype: str = "float16") -> Path:
    """Copy a weights file with its tensors stored as ``dtype`` (metadata kept, digest renewed)."""
    model = load_model(src)
    training = dict(model.metadata.get("training", {}))
    training["stored_dtype"] = dtype
    try:
        return save_model(dst, model, dtype=dtype, training=training, metrics=model.metadata.get("metrics", {}))
    except WeightsError as exc:
        raise WeightsError(f"{src}: {exc}") from None


def describe_weights(path: str | Path) -> list[str]:
    """What a weights file holds and how it was made, as lines for a terminal (``fieldsdk refiners --weights``).

    The network, the initializer it refines and the settings recorded for it (the ones a pipeline
    takes over where its own leave them unset), the windows, the box convention, the validation
    error recorded at training, and where the weights came from (a fine-tune, a soup, an adaptation).
    """
    path = Path(path)
    model = load_model(path)
    meta = model.metadata
    s = model.spec
    settings = ", ".join(f"{k}={v}" for k, v in s.initializer_config.items()) or "default settings"
    lines = [f"{path}: {s.arch}, {model.num_parameters():,} parameters, {s.features.size} inputs",
             f"  {s.mode}" + (f" on {s.initializer} ({settings})" if s.mode == "residual" else " (no initializer)"),
             f"  windows of {s.window} frames, stride {s.stride}; boxes "
             + ("read off the 2D keypoints" if s.features.box_source == "keypoints" else s.features.box_convention)]
    metrics = meta.get("metrics") or {}
    if metrics.get("val_root_error_cm") is not None:
        scale = metrics.get("val_init_root_error_cm")
        whose = " of the source weights (before adaptation)" if "adaptation" in model.metadata else ""
        lines.append(f"  validation root error{whose} {metrics['val_root_error_cm']:.2f} cm"
                     + (f" (geometry {scale:.2f} cm on the same clips)" if scale is not None else ""))
    training = meta.get("training") or {}
    if "soup" in training:
        parts = ", ".join(f"{p.get('name')} x{w:g}" for w, p in zip(training["soup"]["weights"], training["soup"]["of"]))
        lines.append(f"  a weight soup of {parts}")
    init_weights = (training.get("config") or {}).get("init_weights")
    if init_weights:
        lines.append(f"  fine-tuned from {init_weights}")
    adaptation = meta.get("adaptation")
    if adaptation:
        source = (adaptation.get("source") or {}).get("path")
        clips = ", ".join(c.get("name", "?") for c in adaptation.get("clips", []))
        lines.append(f"  adapted ({adaptation.get('method')}) from {source} on {clips or 'no clips'}; "
                     f"adopted: {adaptation.get('adopted')}")
    return lines
