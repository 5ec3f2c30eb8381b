"""Frame-wise MLP refiner: 370 -> 256 -> 256 -> 128 -> 3 (0.194 M parameters). No temporal context."""

from __future__ import annotations

import torch
from torch import nn


class MLPNet(nn.Module):
    #: each output frame depends on its own input frame only: every windowing gives the same answer,
    #: so :class:`~fieldsdk.refiners.model.RefinerModel` runs it once per valid player-frame
    frame_wise = True
    receptive_half_width = 0

    def __init__(self, in_features: int = 370, hidden: tuple[int, ...] = (256, 256, 128),
                 dropout: float = 0.1, out_features: int = 3) -> None:
        super().__init__()
        layers: list[nn.Module] = []
        d = in_features
        for h in hidden:
            layers += [nn.Linear(d, h), nn.GELU(), nn.Dropout(dropout)]
            d = h
        layers.append(nn.Linear(d, out_features))
        self.net = nn.Sequential(*layers)

    def forward(self, x: torch.Tensor, mask: torch.Tensor, extent: torch.Tensor | None = None) -> torch.Tensor:
        """``x`` ``(B, L, F)``, ``mask`` ``(B, L)`` -> ``(B, L, 3)`` (masked frames: input zeroed)."""
        return self.net(x * mask[..., None].to(x.dtype))
