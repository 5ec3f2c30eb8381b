"""Built-in refiners.

``none`` passes the initial root through unchanged (the geometry-only baseline).
``mlp``, ``tcn`` and ``transformer`` are the paper's learned residual refiners; each loads
safetensors weights (the shipped defaults in ``fieldsdk/refiners/shipped/`` unless ``weights`` names
another file, e.g. one written by ``fieldsdk train``).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, ClassVar, Literal

from pydantic import Field, field_validator

import fieldsdk.refiners
from fieldsdk.refiners.box_convention import BoxConventionSetting, matched_sequence, resolved_setting
from fieldsdk import PluginError, Refiner, RootEstimate, Sequence, StageConfig, hookimpl


class IdentityRefiner(Refiner):
    """No refinement: the initializer's root is the answer (the geometry-only baseline)."""

    name = "none"
    context_frames = 0

    def refine(self, sequence: Sequence, init: RootEstimate) -> RootEstimate:
        return init


class LearnedRefinerConfig(StageConfig):
    weights: Path | None = Field(None, description="safetensors weights file (default: the shipped ones)")
    variant: str | None = Field(None, description=(
        "shipped weights by name instead of the default ones (e.g. tcn: 'paper'); ignored when weights is set"))
    batch_size: int | None = Field(None, ge=1, description=(
        "windows per forward pass (default: about 16,384 window positions per pass)"))
    windowing: Literal["exact", "stride", "full"] = Field("exact", description=(
        "exact: the paper's 41-frame windows at stride 8 (each frame in ~5 windows); stride: "
        "41-frame windows without overlap (~5x fewer FLOPs); full: the TCN (or MLP) over each "
        "track's whole span at once (~5x fewer FLOPs, more context; not for the transformer)"))
    mirror: bool | Literal["auto"] = Field("auto", description=(
        "mirror test-time augmentation: also run on the clip's mirror image (pitch reflected across "
        "the halfway line, image flipped, left/right swapped) and average the two answers, at twice "
        "the network's work; auto = on with the exact windowing, off with the fast ones (stride, "
        "full), on for the frame-wise mlp whatever its windowing (docs/refiners.md)"))
    box_convention: BoxConventionSetting = Field("match", description=(
        "match (default): measure the clip's box convention against its own 2D keypoints (how far the boxes "
        "reach below the feet and above the head) and, where the boxes are smooth, move their bottom and top "
        "edges toward the training convention by as much of the difference as is likely real (label-free, "
        "per clip; fieldsdk.refiners.box_convention); as-given: use the boxes as they are; auto: what the "
        "weights were trained with (their features.box_convention)"))
    device: str = Field("cpu", description="torch device, e.g. cpu, cuda, cuda:1 ('cuda' needs a GPU build)")
    bf16: bool | Literal["auto"] = Field("auto", description=(
        "bfloat16 autocast for inference: auto = only where this CPU/GPU runs it faster "
        "(capability check + micro-benchmark, see fieldsdk.refiners.precision)"))

    @field_validator("device")
    @classmethod
    def _check_device(cls, v: str) -> str:
        from fieldsdk.refiners.precision import check_device     # here: listing plugins needs no torch

        return check_device(v)


class LearnedRefiner(Refiner):
    """Base of the learned refiners: loads weights lazily, runs :class:`fieldsdk.refiners.model.RefinerModel`."""

    arch: ClassVar[str] = ""
    #: parameters of the default network (static, for listings without torch)
    parameters: ClassVar[int] = 0
    Config = LearnedRefinerConfig

    def __init__(self, config: Any = None) -> None:
        super().__init__(config)
        self._model = None
        self._path = self._weights_path()        # what can be checked without loading, checked now

    def _weights_path(self):
        from fieldsdk.core.errors import WeightsError
        from fieldsdk.refiners.weights import default_weights_path, shipped_variants

        if self.config.windowing == "full" and self.arch == "transformer":
            raise PluginError("windowing 'full' is not available for the transformer (use 'stride')")
        path = self.config.weights
        if path is None:
            path = default_weights_path(self.arch, self.config.variant)
            if self.config.variant and not path.is_file():
                known = ", ".join(shipped_variants(self.arch)) or "none"
                raise PluginError(f"refiner '{self.name}' has no shipped weights variant "
                                  f"'{self.config.variant}' (shipped variants: {known})")
        elif not Path(path).exists():
            raise WeightsError(f"{path}: no such weights file")
        return path

    @property
    def model(self):
        if self._model is None:
            from fieldsdk.refiners.weights import load_model

            model = load_model(self._path, arch=self.arch)
            model.net.to(self.config.device)
            self._model = model
        return self._model

    @property
    def trained_initializer(self) -> str | None:
        """The initializer a residual model was trained on (None for a direct model)."""
        return self.model.spec.initializer if self.model.spec.mode == "residual" else None

    @property
    def trained_initializer_config(self) -> dict:
        """That initializer's config (settings left out: its defaults)."""
        return dict(self.model.spec.initializer_config)

    @property
    def bf16(self) -> bool:
        """Whether inference runs under bf16 autocast (``bf16="auto"`` resolved once per device)."""
        from fieldsdk.refiners.precision import resolve_bf16

        return resolve_bf16(self.config.bf16, self.config.device, training=False).enabled

    @property
    def frame_wise(self) -> bool:
        """True for a network whose output frame sees only its own input frame (the MLP)."""
        return self.model.frame_wise

    @property
    def mirror(self) -> bool:
        """Whether the mirror pass runs (``mirror="auto"``: with the exact windowing, and with any
        windowing for a frame-wise network such as the MLP, which runs each frame once whatever the
        windowing)."""
        m = self.config.mirror
        if m == "auto":
            return self.config.windowing == "exact" or self.frame_wise
        return bool(m)

    @property
    def box_convention(self) -> str:
        """The boxes the network sees: ``match`` or ``as-given`` (``auto`` resolved from the weights)."""
        return resolved_setting(self.config.box_convention, self.model.spec.features.box_convention)

    @property
    def needs_box_convention(self) -> bool:
        """Whether the clip's box convention is measured (streaming measures it over the whole clip
        first and passes it in ``init.extras['box_convention']``); never for weights whose boxes are
        read off the keypoints (``features.box_source = "keypoints"``)."""
        return self.box_convention == "match" and self.model.spec.features.box_source == "detector"

    def refine(self, sequence: Sequence, init: RootEstimate) -> RootEstimate:
        c = self.config
        if self.needs_box_convention:
            sequence = matched_sequence(sequence, init.extras.get("box_convention"))
        return self.model.refine(sequence, init, batch_size=c.batch_size, windowing=c.windowing,
                                 device=c.device, bf16=self.bf16, progress=self.report_progress,
                                 mirror=self.mirror)

    def context_frames(self) -> int:
        """Frames of context a streamed chunk needs each side to equal a whole-clip run."""
        return self.model.context_frames(self.config.windowing)

    @property
    def needs_track_spans(self) -> bool:
        """Windows (``exact``, ``stride``) and rows (``full``) start at each track's first valid
        frame and end at its last: streaming passes the clip's spans."""
        return True

    def describe(self) -> dict[str, Any]:
        out = super().describe()
        m = self.model
        out.update(weights=m.metadata.get("path"), mode=m.spec.mode, trained_initializer=m.spec.initializer,
                   parameters=m.num_parameters(), bf16=self.bf16, mirror=self.mirror,
                   box_convention=self.box_convention)
        return out

    @classmethod
    def summary_fields(cls) -> dict[str, Any]:
        """Extra columns for ``fieldsdk plugins``: parameter count and the shipped weights.

        Static metadata of the shipped weights (checked against them by tests/test_startup.py),
        so that listing plugins does not import torch.
        """
        path = Path(fieldsdk.refiners.__file__).parent / "shipped" / f"{cls.arch}.safetensors"
        return {"params": f"{cls.parameters / 1e6:.3f}M", "weights": path.name if path.is_file() else "(none shipped)"}


class MLPRefiner(LearnedRefiner):
    """Frame-wise MLP residual refiner (220 -> 256 -> 256 -> 128 -> 3, no temporal context)."""

    name = "mlp"
    arch = "mlp"
    parameters = 155_651


class TCNRefiner(LearnedRefiner):
    """Dilated temporal CNN residual refiner over 41-frame windows (the paper's default)."""

    name = "tcn"
    arch = "tcn"
    parameters = 1_249_475


class TransformerRefiner(LearnedRefiner):
    """Pre-LN Transformer residual refiner over 41-frame windows (key padding mask on invalid frames)."""

    name = "transformer"
    arch = "transformer"
    parameters = 1_214_467


@hookimpl
def register_refiners(register):
    register(IdentityRefiner)
    register(MLPRefiner)
    register(TCNRefiner)
    register(TransformerRefiner)
