"""Typed training configuration (the files in ``fieldsdk/training/configs/`` are TOML of this)."""

from __future__ import annotations

import inspect
import tomllib
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator, model_validator

from fieldsdk.core.errors import InputError, refused_value, setting_location, setting_message
from fieldsdk.refiners.features import FeatureConfig
from fieldsdk.refiners.nets import NETS, build_net
from fieldsdk.refiners.precision import check_device
from fieldsdk.refiners.windows import STRIDE, WINDOW

CONFIG_DIR = Path(__file__).parent / "configs"


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


#: a finite number (no NaN, no infinity): every numeric setting of the optimiser, schedule and loss
Finite = Annotated[float, Field(allow_inf_nan=False)]


class LossConfig(_Strict):
    """Weights of the objective's terms (see :mod:`fieldsdk.training.losses`)."""

    root: Finite = Field(1.0, ge=0, description="Smooth L1 on the normalised root (residual)")
    axis_weights: tuple[Annotated[Finite, Field(ge=0)], Annotated[Finite, Field(ge=0)],
                        Annotated[Finite, Field(ge=0)]] = Field((1.0, 1.0, 2.0), description="x, y, z (depth) weights")
    velocity: Finite = Field(0.5, ge=0, description="Smooth L1 on first differences (normalised)")
    acceleration: Finite = Field(0.25, ge=0, description="Smooth L1 on second differences (normalised)")
    consistency: Finite = Field(1.0, ge=0, description="masked camera-space joint distance, metres")
    reprojection: Finite = Field(0.1, ge=0, description="reprojected joints vs observed 2D keypoints, 100 px units")
    beta: Finite = Field(0.5, gt=0, description="Smooth L1 transition point (normalised units)")


class OptimConfig(_Strict):
    lr: Finite = Field(1.6788e-4, gt=0, description="learning rate (peak of the cosine schedule)")
    weight_decay: Finite = Field(3.2001e-4, ge=0, description="AdamW's decoupled weight decay")
    batch_size: int = Field(64, ge=1, description="windows per step")
    epochs: int = Field(60, ge=1, le=60)
    steps_per_epoch: int | None = Field(None, ge=1, description="cap on steps per epoch (None: a full pass)")
    grad_clip: Finite = Field(1.0, gt=0, description="clip the gradient's norm to this")
    patience: int = Field(10, ge=1, description="early stopping: epochs without a better val root error")
    bf16: bool | Literal["auto"] = Field("auto", description=(
        "run the network's forward/backward under bfloat16 autocast (weights and loss stay float32). "
        "auto: only where it is faster here — a capability check (CPU avx512_bf16/amx_bf16, CUDA bf16) "
        "and a short micro-benchmark, reported in the training log (see fieldsdk.refiners.precision); "
        "on CPUs without native bf16 it is >10x slower"))
    schedule: Literal["constant", "cosine"] = Field("constant", description=(
        "learning-rate schedule: constant (the paper's), or a linear warm-up then cosine decay to "
        "lr * min_lr_ratio over epochs x steps-per-epoch steps (resuming with another optim.epochs "
        "stretches what is left of it)"))
    warmup_steps: int = Field(0, ge=0, description="linear warm-up steps (cosine schedule only)")
    min_lr_ratio: Finite = Field(0.02, ge=0, le=1, description="final lr as a fraction of lr (cosine schedule only)")
    time_limit_min: Finite | None = Field(None, gt=0, description=(
        "stop after the first epoch that ends past this many minutes of this process (None: no limit); "
        "the run stays reproducible with optim.epochs set to the epochs it completed"))


class DataConfig(_Strict):
    train: str = "train"
    val: str = "val"
    max_sequences: int | None = Field(None, ge=1, description="use at most this many training sequences (per data root)")
    max_val_sequences: int | None = Field(None, ge=1)
    val_roots: list[str] = Field(default_factory=list, description=(
        "validate (select the model) on these roots' val split instead of the training roots' own: e.g. "
        "clips of families, rigs or strengths no training root has (an out-of-family validation split); "
        "the training roots then need no val split"))
    frame_stride: int = Field(1, ge=1, description="use every k-th training window (thins the data)")
    mirror: bool = Field(False, description=(
        "add every training clip's mirror image (pitch reflected across the halfway line, camera with "
        "it, image flipped, left/right swapped: fieldsdk.core.mirror) to the training split"))
    airborne_weight: Finite = Field(1.0, ge=1.0, description=(
        "sample training windows with an airborne frame (lowest true foot > 20 cm) this many times more "
        "often (1: uniform)"))
    group_dropout: Finite = Field(0.0, ge=0, lt=1, description=(
        "augmentation: blank each feature group of dropout_groups in a training window with this "
        "probability (its standardised values set to 0, the training mean), each group and window drawn "
        "on its own, so that the refiner learns to answer from the cues left when one is wrong (0: off)"))
    dropout_groups: list[str] = Field(default_factory=lambda: ["pose3d", "pose2d", "box", "camera", "ground"],
                                      description="the feature groups group_dropout may blank")


#: network arguments fieldsdk sets itself
NET_RESERVED = ("in_features", "out_features")


class TrainConfig(_Strict):
    arch: Literal["mlp", "tcn", "transformer"] = "tcn"
    mode: Literal["residual", "direct"] = "residual"
    initializer: str = "ray-ground"
    initializer_config: dict[str, Any] = {}
    window: int = Field(WINDOW, ge=1, description="frames per training window")
    stride: int = Field(STRIDE, ge=1, description="frames between the starts of two windows")
    net: dict[str, Any] = {}
    features: FeatureConfig = FeatureConfig()
    loss: LossConfig = LossConfig()
    optim: OptimConfig = OptimConfig()
    data: DataConfig = DataConfig()
    seed: int = 0
    threads: int | None = Field(1, ge=1, description=(
        "torch CPU threads; 1 by default: on a shared machine several multi-threaded processes "
        "oversubscribe the cores and OpenMP spin-waits make a step >10x slower (None: torch's default)"))
    save_dtype: Literal["float32", "float16"] = "float32"
    device: str = Field("cpu", description=(
        "torch device (cpu, cuda); under torchrun each process takes cuda:LOCAL_RANK"))
    init_weights: Path | None = Field(None, description=(
        "fine-tune: start from this weights file's (or shipped weights' name, e.g. tcn) network and "
        "keep its feature and target statistics "
        "(its architecture, net sizes, mode and feature groups must match this config)"))

    @field_validator("device")
    @classmethod
    def _device_exists(cls, v: str) -> str:
        return check_device(v)

    @model_validator(mode="after")
    def _net_builds(self) -> "TrainConfig":
        """The ``net`` settings are the network's own: checked (and the network built once) here, before
        any data are prepared."""
        params = [p for p in inspect.signature(NETS[self.arch]).parameters if p not in NET_RESERVED]
        for k in self.net:
            if k in NET_RESERVED:
                raise ValueError(f"net.{k}: set by fieldsdk (the feature groups give the inputs, the output is the "
                                 "3D root), not a setting")
            if k not in params:
                raise ValueError(f"net.{k}: not a setting of the {self.arch} network; its settings: "
                                 f"{', '.join(params)}")
        try:
            build_net(self.arch, in_features=self.features.size, **self.net)
        except (TypeError, ValueError, RuntimeError) as exc:
            raise ValueError(f"net: the {self.arch} network cannot be built with {self.net} "
                             f"({str(exc).splitlines()[0]})") from None
        return self

    @model_validator(mode="after")
    def _stride_fits_the_window(self) -> "TrainConfig":
        if self.stride > self.window:
            raise ValueError(f"stride: {self.stride} is more than the window of {self.window} frames (frames "
                             "between two windows would never be seen); expected 1 <= stride <= window")
        return self

    @model_validator(mode="after")
    def _dropout_groups_exist(self) -> "TrainConfig":
        if self.data.group_dropout > 0:
            unknown = [g for g in self.data.dropout_groups if g not in self.features.groups]
            if unknown:
                raise ValueError(f"data.dropout_groups: {', '.join(unknown)} is not a feature group of this "
                                 f"config (its groups: {', '.join(self.features.groups)})")
        return self


def load_config(path: str | Path | None = None, overrides: dict[str, Any] | None = None) -> TrainConfig:
    """A config from a TOML file (a bare name ``tcn`` means ``configs/tcn.toml``), with overrides.

    ``overrides`` are dotted keys, e.g. ``{"optim.epochs": 5, "mode": "direct"}``.
    """
    data: dict[str, Any] = {}
    if path is not None:
        p = Path(path)
        if not p.suffix and not p.exists():
            p = CONFIG_DIR / f"{p}.toml"
        if not p.is_file():
            known = ", ".join(sorted(q.stem for q in CONFIG_DIR.glob("*.toml")))
            raise InputError(f"no such training config (built in: {known})", file=str(p))
        try:
            data = tomllib.loads(p.read_text())
        except tomllib.TOMLDecodeError as exc:
            raise InputError(f"not valid TOML ({exc})", file=str(p)) from None
    for key, value in (overrides or {}).items():
        d = data
        *head, last = key.split(".")
        for i, h in enumerate(head):
            d = d.setdefault(h, {})
            if not isinstance(d, dict):
                where = ".".join(head[:i + 1])
                raise InputError(f"--set {key}: '{where}' is a setting of its own ({d!r}), not a group of settings; "
                                 f"expected --set {where}=VALUE", file=str(path) if path else None,
                                 field=where)
        d[last] = value
    try:
        return TrainConfig.model_validate(data)
    except ValidationError as exc:
        e = exc.errors()[0]
        got = "" if e["type"] in ("missing", "extra_forbidden") else refused_value(e.get("input"))
        raise InputError(f"{setting_message(e)}{got if e['loc'] else ''}", file=str(path) if path else None,
                         field=setting_location(e["loc"]) or None) from None
